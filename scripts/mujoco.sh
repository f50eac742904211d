# Sourced by setup.sh, main.sh, test.sh, env.sh and CI: which MuJoCo 2.2.2 pofd builds and
# runs on. POFD_MUJOCO=wheel (the default on x86_64 CPUs with AVX): the library and headers
# of PyPI's mujoco==2.2.2 wheel, built with AVX, unpacked by setup.sh under POFD_MUJOCO_DIR.
# POFD_MUJOCO=debian (the default elsewhere): Debian's libmujoco-dev. Same version, headers
# and soname; the wheel's is 1.25-1.38x faster per mj_step (docs/BENCHMARKS.md).
if [ -n "${POFD_MUJOCO:-}" ]; then
    mujoco=$POFD_MUJOCO
elif [ "$(uname -m)" = x86_64 ] && grep -qw avx /proc/cpuinfo 2>/dev/null; then
    mujoco=wheel
else
    mujoco=debian
fi
case "$mujoco" in
    debian | wheel) ;;
    *) echo "POFD_MUJOCO is '$mujoco'; it must be debian or wheel" >&2; return 1 ;;
esac
mujoco_dir=${POFD_MUJOCO_DIR:-$HOME/.local/share/pofd/mujoco-2.2.2-wheel}
mujoco_wheel=mujoco-2.2.2-cp310-cp310-manylinux_2_17_x86_64.manylinux2014_x86_64.whl
mujoco_wheel_sha256=a074ea3d63ecc504367df46aa73b3066cd9e7d7ebfe8a48261fba04a9ca232ea

# Downloads the wheel with pip, checks its SHA-256 and unpacks its library and headers into
# DIR (lib/, include/mujoco/), unless DIR already holds them.
mujoco_fetch_wheel() {
    local dir=$1
    [ -e "$dir/lib/libmujoco.so.2.2.2" ] && return 0
    echo "mujoco: taking MuJoCo 2.2.2 from PyPI's wheel into $dir"
    local download
    download=$(mktemp -d)
    python3 -m pip download -q --disable-pip-version-check --no-deps \
        --only-binary=:all: --platform manylinux_2_17_x86_64 --python-version 310 \
        -d "$download" mujoco==2.2.2
    echo "$mujoco_wheel_sha256  $download/$mujoco_wheel" | sha256sum --check --quiet ||
        { echo "mujoco: the downloaded wheel's SHA-256 is not the pinned one" >&2; return 1; }
    python3 "$(dirname "${BASH_SOURCE[0]}")/unpack_mujoco_wheel.py" "$download/$mujoco_wheel" "$dir"
    rm -rf "$download"
}

# After setup.sh: the wheel's environment for the build and the processes started from here.
mujoco_env() {
    if [ "$mujoco" = wheel ]; then
        # shellcheck source=/dev/null
        source "$mujoco_dir/env.sh"
    fi
}
