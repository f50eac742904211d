# Sourced into a shell, from the repository root (`source scripts/env.sh`): the MuJoCo that
# scripts/setup.sh installed, for `cargo build`, `cargo test` and the binaries by hand, as
# scripts/main.sh and scripts/test.sh use it. With the wheel (the default on x86_64 with AVX)
# it sets MUJOCO_DIR and LD_LIBRARY_PATH; with POFD_MUJOCO=debian there is nothing to set.
# shellcheck source=scripts/mujoco.sh
if source "$(dirname "${BASH_SOURCE[0]}")/mujoco.sh"; then
    if [ "$mujoco" = wheel ] && [ ! -e "$mujoco_dir/env.sh" ]; then
        echo "env: no MuJoCo under $mujoco_dir yet: run scripts/setup.sh first" >&2
    else
        mujoco_env
    fi
fi
