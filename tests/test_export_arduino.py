"""The example Arduino sketch (docs/arduino) compiles against the generated controller and drives the bridge."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from derive.controllers import load_controller
from validate import deploy
from validate.deploy import codegen

SKETCH = Path(__file__).resolve().parents[1] / "docs" / "arduino" / "flywheel_bike.ino"
CXX = shutil.which("g++") or shutil.which("c++")
CC = shutil.which("gcc") or shutil.which("cc")

# A minimal stand-in for the Arduino core and Wire: a fake MPU-6050 that reports a fixed tilt.
STUB = r"""
#include <stdint.h>
#include <stdio.h>
#include <math.h>
#define HIGH 1
#define LOW 0
#define OUTPUT 1
static unsigned long fake_us = 0;
static int pin_state[20];
static int last_pwm = -1;
static float fake_tilt_rad = 0.0f;
static void pinMode(int, int) {}
static void digitalWrite(int pin, int v) { pin_state[pin] = v; }
static void analogWrite(int, int duty) { last_pwm = duty; }
static unsigned long micros() { return fake_us; }
static void delay(unsigned long ms) { fake_us += 1000UL * ms; }
struct TwoWire {
    uint8_t reg = 0, buf[14] = {0}; int pos = 0;
    void begin() {}
    void setClock(long) {}
    void beginTransmission(uint8_t) {}
    void write(uint8_t r) { reg = r; }
    uint8_t endTransmission(bool = true) { return 0; }
    uint8_t requestFrom(uint8_t, uint8_t n) {
        int16_t ay = (int16_t)lround(16384.0 * sin(fake_tilt_rad));
        int16_t az = (int16_t)lround(16384.0 * cos(fake_tilt_rad));
        for (int i = 0; i < 14; ++i) buf[i] = 0;
        buf[2] = (uint8_t)((uint16_t)ay >> 8); buf[3] = (uint8_t)(ay & 0xff);
        buf[4] = (uint8_t)((uint16_t)az >> 8); buf[5] = (uint8_t)(az & 0xff);
        pos = 0; return n;
    }
    uint8_t read() { return buf[pos++]; }
};
static TwoWire Wire;
"""

MAIN = r"""
#include "Wire.h"
#include "flywheel_bike.ino"
int main(int argc, char **argv) {
    fake_tilt_rad = (float)atof(argv[1]);
    setup();
    for (int k = 0; k < 50; ++k) { fake_us += 10000UL; loop(); }
    printf("%d %d %d\n", last_pwm, pin_state[7], pin_state[8]);
    return 0;
}
"""


def _host_sketches(d, stub, main_cpp, builds):
    """The sketch with ncfmr2's generated C, compiled for the host against the stubbed Arduino API.

    ``builds``: {executable name: extra compiler flags}; returns {name: path}.
    """
    assert CXX is not None and CC is not None, "the test suite needs gcc and g++"
    dc = deploy.discretize(load_controller("paper:ncfmr2").ss, 0.01, "tustin", prewarp=150.0, name="ncfmr2")
    real = deploy.sos_realization(dc, u_max=15.0, anti_windup="conditioning")
    codegen.write_c(codegen.generate_c(real, "paper:ncfmr2"), d)
    shutil.copy(SKETCH, d / "flywheel_bike.ino")
    (d / "Wire.h").write_text("#pragma once\n#include <stdlib.h>\n" + stub)  # found by <Wire.h> via -I
    (d / "main.cpp").write_text(main_cpp)
    subprocess.run([CC, "-std=c99", "-Wall", "-Werror", "-c", "-o", str(d / "ctrl.o"),
                    str(d / codegen.SOURCE_NAME)], check=True, capture_output=True)
    out = {}
    for name, flags in builds.items():
        subprocess.run([CXX, "-std=c++11", "-Wall", "-Wno-unused-function", "-Werror", *flags, f"-I{d}", "-x", "c++",
                        "-o", str(d / name), str(d / "main.cpp"), "-x", "none", str(d / "ctrl.o"), "-lm"],
                       check=True, capture_output=True, text=True, cwd=d)
        out[name] = d / name
    return out


@pytest.fixture(scope="module")
def sketch_binary(tmp_path_factory):
    return _host_sketches(tmp_path_factory.mktemp("arduino"), STUB, MAIN, {"sketch": ()})["sketch"]


@pytest.mark.parametrize("tilt_deg, in1, in2", [(1.0, 1, 0), (-1.0, 0, 1)])
def test_sketch_saturates_towards_upright_for_a_held_tilt(sketch_binary, tilt_deg, in1, in2):
    # a tilt held for 0.5 s: ncfmr2 asks for far more than 15 V, so full PWM in the direction of sign(U)
    out = subprocess.run([str(sketch_binary), repr(math.radians(tilt_deg))], check=True, capture_output=True,
                         text=True).stdout.split()
    assert [int(v) for v in out] == [255, in1, in2]


def test_sketch_switches_off_beyond_the_fall_angle(sketch_binary):
    out = subprocess.run([str(sketch_binary), repr(math.radians(30.0))], check=True, capture_output=True,
                         text=True).stdout.split()
    assert int(out[0]) == 0


# The logging mode's extra Arduino calls: Serial prints to stdout, an encoder that never turns.
LOG_STUB = r"""
#define INPUT_PULLUP 2
#define CHANGE 1
static int digitalRead(int) { return 0; }
static int digitalPinToInterrupt(int p) { return p; }
static void attachInterrupt(int, void (*)(), int) {}
static void noInterrupts() {}
static void interrupts() {}
struct SerialPort {
    void begin(long) {}
    void print(char c) { putchar(c); }
    void print(double x, int digits) { printf("%.*f", digits, x); }
    void println(const char *s) { printf("%s\n", s); }
    void println(double x, int digits) { printf("%.*f\n", digits, x); }
};
static SerialPort Serial;
"""

LOG_MAIN = r"""
#include "Wire.h"
#include "flywheel_bike.ino"
int main(int argc, char **argv) {
    fake_tilt_rad = (float)atof(argv[1]);
    setup();
    for (int k = 0; k < 2100; ++k) { fake_us += 10000UL; loop(); }
    return 0;
}
"""


@pytest.fixture(scope="module")
def logging_sketches(tmp_path_factory):
    builds = {f"sketch_log{mode}": (f"-DFLYWHEEL_BIKE_LOG={mode}",) for mode in (1, 2, 3)}
    exes = _host_sketches(tmp_path_factory.mktemp("arduino_log"), STUB + LOG_STUB, LOG_MAIN, builds)
    return {mode: exes[f"sketch_log{mode}"] for mode in (1, 2, 3)}


@pytest.mark.parametrize("mode, kind, tilt", [(1, "clamped", 0.0), (2, "balancing", 0.001), (3, "hanging", 3.0)])
def test_logging_mode_prints_the_identify_csv(logging_sketches, mode, kind, tilt, tmp_path):
    """The sketch's logging mode prints exactly the CSV `identify` reads, 20 s at 10 ms, the excitation
    built in (a PRBS of both signs; the hanging mode brakes, U = 0)."""
    from derive.identify.logs import read_log

    text = subprocess.run([str(logging_sketches[mode]), repr(tilt)], check=True, capture_output=True,
                          text=True).stdout
    path = tmp_path / f"{kind}.csv"
    path.write_text(text)
    log = read_log(kind, path)
    assert log.n == 2001 and log.t[-1] == pytest.approx(20.0)
    assert np.allclose(np.diff(log.t), 0.01, atol=1e-3)
    if mode == 1:
        # 6 V of a 15 V supply is duty 102/255: applied exactly 6 V
        assert np.allclose(np.abs(log.u), 6.0, atol=1e-4)
        assert log.u.min() < 0 < log.u.max()
    elif mode == 3:
        assert np.all(log.u == 0.0)
        assert np.allclose(log.alpha, tilt, atol=1e-3)
    else:
        assert np.all(np.abs(log.u) <= 15.0)
