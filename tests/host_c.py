"""The exported controller's C compiled for the host and loaded with ctypes (software in the loop).

The flags are the export's own checks: C99, pedantic, every warning an error, and
``-ffp-contract=off`` (no fused multiply-add), so that the host runs the float32 operations in
the order the generated code writes them, as the ATmega328P does.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

#: The host's C compiler; the suite needs one (the simulators are compiled too).
CC = shutil.which("gcc") or shutil.which("cc")
#: Flags of every host compilation of the generated C.
CFLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-ffp-contract=off")


def load_controller(c_file, lib_path=None):
    """``lib = load_controller("out/flywheel_bike_controller.c")``: compile, load, ``flywheel_bike_init()``.

    ``lib.flywheel_bike_step(tilt)`` is then the C's step (float32 in, saturated V out).
    """
    assert CC is not None, "the test suite needs a C compiler (gcc or cc)"
    c_file = Path(c_file)
    lib_path = Path(lib_path) if lib_path is not None else c_file.with_name("libflywheel_bike.so")
    subprocess.run([CC, *CFLAGS, "-shared", "-fPIC", "-o", str(lib_path), str(c_file), "-lm"], check=True,
                   capture_output=True, text=True)
    lib = ctypes.CDLL(str(lib_path))
    lib.flywheel_bike_step.restype = ctypes.c_float
    lib.flywheel_bike_step.argtypes = [ctypes.c_float]
    lib.flywheel_bike_init.restype = None
    lib.flywheel_bike_reset.restype = None
    lib.flywheel_bike_init()
    return lib
