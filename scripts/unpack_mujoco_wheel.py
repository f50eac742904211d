#!/usr/bin/env python3
"""Unpacks the library and headers of PyPI's mujoco 2.2.2 wheel (a zip) into DIR/lib and
DIR/include/mujoco, with the libmujoco.so link the linker looks for.

Usage: unpack_mujoco_wheel.py WHEEL DIR
"""

import os
import shutil
import sys
import zipfile


def main():
    wheel, root = sys.argv[1], sys.argv[2]
    with zipfile.ZipFile(wheel) as z:
        for name in z.namelist():
            if name == "mujoco/libmujoco.so.2.2.2":
                target = os.path.join(root, "lib", "libmujoco.so.2.2.2")
            elif name.startswith("mujoco/include/mujoco/") and name.endswith(".h"):
                target = os.path.join(root, "include", "mujoco", os.path.basename(name))
            else:
                continue
            os.makedirs(os.path.dirname(target), exist_ok=True)
            with z.open(name) as src, open(target, "wb") as dst:
                shutil.copyfileobj(src, dst)
    link = os.path.join(root, "lib", "libmujoco.so")
    if os.path.lexists(link):
        os.remove(link)
    os.symlink("libmujoco.so.2.2.2", link)


if __name__ == "__main__":
    main()
