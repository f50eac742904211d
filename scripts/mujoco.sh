# Sourced by setup.sh, main.sh and test.sh: which MuJoCo 2.2.2 pofd builds and runs on.
# POFD_MUJOCO=debian (the default): Debian's libmujoco-dev. POFD_MUJOCO=wheel: the library and
# headers of PyPI's mujoco==2.2.2 wheel, unpacked by setup.sh under POFD_MUJOCO_DIR.
mujoco=${POFD_MUJOCO:-debian}
case "$mujoco" in
    debian | wheel) ;;
    *) echo "POFD_MUJOCO is '$mujoco'; it must be debian or wheel" >&2; exit 1 ;;
esac
mujoco_dir=${POFD_MUJOCO_DIR:-$HOME/.local/share/pofd/mujoco-2.2.2-wheel}
mujoco_wheel=mujoco-2.2.2-cp310-cp310-manylinux_2_17_x86_64.manylinux2014_x86_64.whl
mujoco_wheel_sha256=a074ea3d63ecc504367df46aa73b3066cd9e7d7ebfe8a48261fba04a9ca232ea

# After setup.sh: the wheel's environment for the build and the processes started from here.
mujoco_env() {
    if [ "$mujoco" = wheel ]; then
        # shellcheck source=/dev/null
        source "$mujoco_dir/env.sh"
    fi
}
