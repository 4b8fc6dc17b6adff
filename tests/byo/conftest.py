"""FMUs from toolchains other than the project's own, built once per test session.

- CasADi's DaeBuilder FMU export (FMI 3.0 model exchange, C code compiled with gcc): a 3-DOF
  boat with the hovercraft's nominal equations, a bouncing ball (state event), a model whose
  output turns NaN.
- PythonFMU (FMI 2.0 co-simulation, a Python class behind a prebuilt C++ shim): the same boat
  with fixed-step RK4 inside, for the libcosimpy cross-check; and a model whose doStep fails.
"""

from __future__ import annotations

import math
import os
import shutil
import textwrap
from pathlib import Path

import fmpy
import pytest

from controllers.hovercraft.model import load_params

ROOT = Path(__file__).parents[2]
BOAT_STATES = ("x", "y", "psi", "u", "v", "r")
UNITS = {"x": "m", "y": "m", "psi": "rad", "u": "m/s", "v": "m/s", "r": "rad/s"}


def _casadi_export(dae, out_dir: Path) -> Path:
    """export_fmu + compile_fmu + pack_fmu, in out_dir (the export writes to the cwd)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cwd = os.getcwd()
    os.chdir(out_dir)
    try:
        files = dae.export_fmu({"no_warning": True})
        include = str(Path(fmpy.__file__).parent / "c-code")
        files = dae.compile_fmu(files, {"include_dirs": [include]})
        return out_dir / dae.pack_fmu(files, {})
    finally:
        os.chdir(cwd)


def casadi_boat(out_dir: Path) -> Path:
    """The hovercraft's nominal 3-DOF model (no disturbances, no saturation) as FMI 3.0 ME."""
    import casadi as ca

    p = load_params()
    dae = ca.DaeBuilder("boat")
    s = {n: dae.add(n, {"start": p[f"x0_{n}"], "unit": UNITS[n],
                        "description": f"state {n}"}) for n in BOAT_STATES}
    tau_u = dae.add("tau_u", "input", {"unit": "N", "description": "surge thrust"})
    tau_r = dae.add("tau_r", "input", {"unit": "N.m", "description": "yaw moment"})
    m = dae.add("m", "parameter", "tunable", {"start": p["m"], "unit": "kg",
                                              "description": "mass"})
    jz = p["Jz"] * m / p["m"]  # the inertia scales with the mass (a uniform hull)
    c, sn = ca.cos(s["psi"]), ca.sin(s["psi"])
    u, v, r = s["u"], s["v"], s["r"]
    dae.eq(dae.der(s["x"]), u * c - v * sn)
    dae.eq(dae.der(s["y"]), u * sn + v * c)
    dae.eq(dae.der(s["psi"]), r)
    dae.eq(dae.der(u), v * r + (-p["Xu"] * u - p["Xuu"] * ca.fabs(u) * u + tau_u) / m)
    dae.eq(dae.der(v), -u * r + (-p["Yv"] * v - p["Yvv"] * ca.fabs(v) * v) / m)
    dae.eq(dae.der(r), (-p["Nr"] * r - p["Nrr"] * ca.fabs(r) * r + tau_r) / jz)
    speed = dae.add("speed", "output", {"unit": "m/s", "description": "speed over ground"})
    dae.eq(speed, ca.sqrt(u * u + v * v))
    return _casadi_export(dae, out_dir)


BALL_H0, BALL_E, G = 1.0, 0.8, 9.81


def casadi_ball(out_dir: Path) -> Path:
    """A bouncing ball: h'' = -g, v := -e v when h < 0 (a state event)."""
    import casadi as ca

    dae = ca.DaeBuilder("ball")
    h = dae.add("h", {"start": BALL_H0, "unit": "m", "description": "height"})
    v = dae.add("v", {"start": 0.0, "unit": "m/s", "description": "vertical speed"})
    e = dae.add("e", "parameter", "tunable", {"start": BALL_E,
                                              "description": "coefficient of restitution"})
    dae.eq(dae.der(h), v)
    dae.eq(dae.der(v), -G)
    dae.when(h < 0, [dae.reinit("v", -e * v)])
    return _casadi_export(dae, out_dir)


def casadi_nan(out_dir: Path) -> Path:
    """y = sqrt(x) with x' = -1, x(0) = 1: y is NaN after t = 1 s."""
    import casadi as ca

    dae = ca.DaeBuilder("drain")
    x = dae.add("x", {"start": 1.0})
    y = dae.add("y", "output", {"description": "sqrt of x"})
    tau_u = dae.add("tau_u", "input", {"unit": "N"})
    tau_r = dae.add("tau_r", "input", {"unit": "N.m"})
    dae.eq(dae.der(x), -1.0 + 1e-9 * (tau_u + tau_r))
    dae.eq(y, ca.sqrt(x))
    return _casadi_export(dae, out_dir)


def ball_analytic(t: float, h0: float = BALL_H0, e: float = BALL_E) -> tuple[float, float]:
    """Height and speed of the bouncing ball at t (dropped from rest)."""
    t_hit = math.sqrt(2 * h0 / G)
    if t < t_hit:
        return h0 - 0.5 * G * t * t, -G * t
    v_up, t0 = e * G * t_hit, t_hit
    while True:
        flight = 2 * v_up / G
        if t < t0 + flight:
            tau = t - t0
            return v_up * tau - 0.5 * G * tau * tau, v_up - G * tau
        t0, v_up = t0 + flight, e * v_up


PYTHONFMU_BOAT = '''
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

P = {params!r}


class PyBoat(Fmi2Slave):
    author = "hilbench tests"
    description = "3-DOF boat (hovercraft nominal model), RK4 with 1 ms steps inside doStep"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x, self.y, self.psi = 0.0, P["x0_y"], 0.0
        self.u = self.v = self.r = 0.0
        self.tau_u = self.tau_r = 0.0
        self.m = P["m"]
        for name in ("x", "y", "psi", "u", "v", "r"):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        description="state " + name))
        self.register_variable(Real("tau_u", causality=Fmi2Causality.input))
        self.register_variable(Real("tau_r", causality=Fmi2Causality.input))
        self.register_variable(Real("m", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def f(self, s):
        psi, u, v, r = s[2], s[3], s[4], s[5]
        m, jz = self.m, P["Jz"] * self.m / P["m"]
        c, sn = math.cos(psi), math.sin(psi)
        return [u * c - v * sn, u * sn + v * c, r,
                v * r + (-P["Xu"] * u - P["Xuu"] * abs(u) * u + self.tau_u) / m,
                -u * r + (-P["Yv"] * v - P["Yvv"] * abs(v) * v) / m,
                (-P["Nr"] * r - P["Nrr"] * abs(r) * r + self.tau_r) / jz]

    def do_step(self, current_time, step_size):
        n = max(1, round(step_size / 0.001))
        h = step_size / n
        s = [self.x, self.y, self.psi, self.u, self.v, self.r]
        for _ in range(n):
            k1 = self.f(s)
            k2 = self.f([a + h / 2 * b for a, b in zip(s, k1)])
            k3 = self.f([a + h / 2 * b for a, b in zip(s, k2)])
            k4 = self.f([a + h * b for a, b in zip(s, k3)])
            s = [a + h / 6 * (b + 2 * c + 2 * d + e)
                 for a, b, c, d, e in zip(s, k1, k2, k3, k4)]
        self.x, self.y, self.psi, self.u, self.v, self.r = s
        return True
'''

PYTHONFMU_FAILING = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Status


class Failing(Fmi2Slave):
    description = "doStep fails at t >= 0.2 s"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = self.tau_u = self.tau_r = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("tau_u", causality=Fmi2Causality.input))
        self.register_variable(Real("tau_r", causality=Fmi2Causality.input))

    def do_step(self, current_time, step_size):
        if current_time >= 0.2 - 1e-9:
            self.log("pump pressure out of range: 12.5 bar", status=Fmi2Status.error)
            return False
        self.y = current_time
        return True
'''


def pythonfmu_build(source: str, name: str, out_dir: Path) -> Path:
    from pythonfmu import FmuBuilder

    out_dir.mkdir(parents=True, exist_ok=True)
    script = out_dir / f"{name}.py"
    script.write_text(textwrap.dedent(source))
    return Path(FmuBuilder.build_FMU(script, dest=out_dir))


# A third-party plant with no vehicle names (test_any_signal.py, test_tracking_any_signal.py):
# level h, temperature and a lag x1, driven by heater and q_in
TANK = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Tank(Fmi2Slave):
    description = "A heated tank: level h, temperature, a lag x1; no vehicle names"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.h, self.temperature, self.x1 = 0.2, 20.0, 0.0
        self.heater = self.q_in = 0.0
        for name in ("h", "temperature", "x1"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        for name in ("heater", "q_in"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))

    def do_step(self, current_time, step_size):
        n = max(1, round(step_size / 0.001))
        dt = step_size / n
        for _ in range(n):
            q = min(max(self.q_in, 0.0), 2.0)
            p = min(max(self.heater, 0.0), 500.0)
            self.h += dt * (q - 0.5 * self.h)
            self.temperature += dt * (p - 2.0 * (self.temperature - 20.0)) / 10.0
            self.x1 += dt * (-self.x1 + self.h)
        return True
'''

TANK_SIGNALS = """
[signals.state]
h = { var = "h", unit = "m" }
temperature = { var = "temperature" }
x1 = { var = "x1" }
[signals.actuators]
heater = { var = "heater", scale = 500.0, limits = [0.0, 500.0] }
q_in = { var = "q_in", limits = [0.0, 2.0] }
"""


@pytest.fixture(scope="session")
def tank(tmp_path_factory) -> Path:
    """The PythonFMU tank, built once per session."""
    pytest.importorskip("pythonfmu")
    return pythonfmu_build(TANK, "Tank", tmp_path_factory.mktemp("tank"))


def tank_binding(path: Path, tank: Path, extra: str = "") -> Path:
    """The tank's binding file (its signals, then ``extra`` TOML, e.g. a [mavlink] map)."""
    path.write_text(f'fmu = "{tank}"\n{TANK_SIGNALS}{extra}')
    return path


@pytest.fixture(scope="session")
def byo_fmus(tmp_path_factory) -> dict[str, Path]:
    """Every second-toolchain FMU of these tests, built once."""
    base = tmp_path_factory.mktemp("byo_fmus")
    out = {
        "boat3": casadi_boat(base / "casadi_boat"),
        "ball3": casadi_ball(base / "casadi_ball"),
        "nan3": casadi_nan(base / "casadi_nan"),
    }
    try:
        import pythonfmu  # noqa: F401
    except ImportError:
        return out
    params = {k: v for k, v in load_params().items()}
    out["boat2"] = pythonfmu_build(PYTHONFMU_BOAT.format(params=params), "PyBoat",
                                   base / "pyboat")
    out["failing2"] = pythonfmu_build(PYTHONFMU_FAILING, "Failing", base / "failing")
    return out


def need(byo_fmus: dict, key: str) -> Path:
    if key not in byo_fmus:
        pytest.skip("pythonfmu is not installed (pip install pythonfmu)")
    return byo_fmus[key]


def write_binding(path: Path, fmu: Path, states: dict[str, str], actuators: str = "",
                  parameters: str = "", solver: str = "", extra: str = "") -> Path:
    """A binding file: states as {signal: var}, the other sections as TOML text."""
    lines = [f'fmu = "{fmu}"', extra, "[signals.state]"]
    lines += [f'{k} = {{ var = "{v}" }}' for k, v in states.items()]
    if actuators:
        lines += ["[signals.actuators]", actuators]
    if parameters:
        lines += ["[signals.parameters]", parameters]
    if solver:
        lines += ["[solver]", solver]
    path.write_text("\n".join(lines) + "\n")
    return path


BOAT_ACTUATORS = """\
tau_u = { var = "tau_u", unit = "N", channel = 0, scale = 1.5, limits = [-1.5, 1.5] }
tau_r = { var = "tau_r", unit = "N.m", channel = 1, scale = 2.0, limits = [-2.0, 2.0] }"""


def boat_binding(path: Path, fmu: Path, solver: str = "", fmi_version: int = 3) -> Path:
    text = write_binding(path, fmu, {n: n for n in BOAT_STATES}, BOAT_ACTUATORS,
                         'mass = { var = "m" }', solver,
                         f'fmi_version = {fmi_version}\nvehicle = "surface_boat"').read_text()
    path.write_text(text)
    return path


def copy(src: Path, dst: Path) -> Path:
    shutil.copy(src, dst)
    return dst
