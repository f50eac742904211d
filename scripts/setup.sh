#!/usr/bin/env bash
# Installs what pofd needs on a fresh Debian 12 machine with a Rust toolchain, skipping what
# is already there: MuJoCo 2.2.2, libclang (bindgen), Mesa's offscreen OpenGL (libosmesa6,
# for `pofd render`), cargo-nextest for the tests, and the Python packages the tests check
# pofd's files with. Safe to run again.
#
# MuJoCo (scripts/mujoco.sh decides which): by default on x86_64 CPUs with AVX, the library
# and headers of PyPI's `mujoco==2.2.2` wheel, built with AVX (faster per mj_step;
# docs/BENCHMARKS.md), unpacked under POFD_MUJOCO_DIR (default
# ~/.local/share/pofd/mujoco-2.2.2-wheel) once its SHA-256 is checked, with an env.sh there
# that points the build (MUJOCO_DIR) and the loader (LD_LIBRARY_PATH) at it (the scripts
# source it themselves; `source scripts/env.sh` does it for a shell). POFD_MUJOCO=debian (the
# default elsewhere) installs Debian's libmujoco-dev instead.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/mujoco.sh

packages=(libclang-dev pkg-config libosmesa6)
[ "$mujoco" = wheel ] || packages+=(libmujoco-dev)
python3 -m pip --version >/dev/null 2>&1 || packages+=(python3-pip)
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing ${missing[*]} from apt"
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    $sudo apt-get update -q
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q "${missing[@]}"
fi
if [ "$mujoco" = wheel ]; then
    mujoco_fetch_wheel "$mujoco_dir"
    {
        echo "# MuJoCo 2.2.2 from PyPI's wheel, for pofd's build and the processes it starts."
        echo "export MUJOCO_DIR=\"$mujoco_dir\""
        echo "export LD_LIBRARY_PATH=\"$mujoco_dir/lib\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}\""
    } > "$mujoco_dir/env.sh"
    echo "setup: MuJoCo from the wheel in $mujoco_dir; for cargo by hand: source scripts/env.sh"
else
    version=$(dpkg-query -W -f='${Version}' libmujoco-dev)
    case "$version" in
        2.2.2*) ;;
        *) echo "setup: libmujoco-dev is $version; pofd needs 2.2.2 (Debian 12's)" >&2; exit 1 ;;
    esac
fi

if ! cargo nextest --version >/dev/null 2>&1; then
    echo "setup: installing cargo-nextest"
    cargo install --locked cargo-nextest
fi

# Python packages the tests read pofd's outputs with, as users would: TensorBoard's event
# reader (the run's event files), onnxruntime (an exported policy), Pillow (a rendered GIF).
# Each as `module:requirement`.
python_packages=(tensorboard:tensorboard==2.22.0 onnxruntime:onnxruntime==1.32.0
    numpy:numpy==2.4.6 PIL:pillow==13.0.0)
python_missing=()
for p in "${python_packages[@]}"; do
    python3 -c "import ${p%%:*}" 2>/dev/null || python_missing+=("${p#*:}")
done
if [ ${#python_missing[@]} -gt 0 ]; then
    echo "setup: installing ${python_missing[*]} from PyPI"
    python3 -m pip install -q --disable-pip-version-check "${python_missing[@]}"
fi
