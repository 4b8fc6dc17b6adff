"""Process entry point: the hovercraft NMPC as its own OS process speaking MAVLink.

    python -m controllers.hovercraft --link udp:127.0.0.1:14560 \\
        --binding fmus/hovercraft/binding.toml --reference case1 [--solver rti|ipopt] \\
        [--qp hpipm|kkt]

The testbench starts it with --link, --binding and --period; started by hand against a
waiting testbench (`hilbench run ... --external`) it is the external controller of HIL.
`python -m controllers.hovercraft_nmpc` is the old name of this entry point and still works.
`--mode dmpc|etmpc|eanmpc` selects the paper's event-triggered variants
(docs/hovercraft_etmpc.md); without it the controller and its telemetry are today's DMPC.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np

from controllers.common.entry import Step, mavlink_parser, serve_mavlink
from controllers.common.references import parse_reference
from controllers.common.status import hovercraft_code
from controllers.hovercraft.event import APPLY, MODES, SEND, EventSettings, EventTriggeredNMPC
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings

__all__ = ["STATE", "main", "parse_reference"]

STATE = ("x", "y", "psi", "u", "v", "r")
PROG = "controllers.hovercraft"


def _parser() -> argparse.ArgumentParser:
    ap = mavlink_parser(PROG, __doc__, period=0.1)  # --link, --binding, --period, --idle-timeout
    ap.add_argument("--reference", default="case1", help="case1 | case2 [:key=value,...]")
    ap.add_argument("--horizon", type=int, default=8, help="prediction horizon Np")
    ap.add_argument("--solver", choices=("rti", "ipopt"), default="rti")
    ap.add_argument("--qp", choices=("hpipm", "kkt"), default="hpipm",
                    help="the RTI's QP: HPIPM, or the compiled KKT active-set step (HPIPM "
                    "when it does not settle)")
    ev = ap.add_argument_group("event-triggered NMPC (docs/hovercraft_etmpc.md); without "
                               "--mode: today's DMPC and its telemetry")
    ev.add_argument("--mode", choices=MODES, help="dmpc | etmpc | eanmpc")
    ev.add_argument("--calibration", help="mu, L_p, eps: controllers.hovercraft.calibrate's "
                    "JSON")
    ev.add_argument("--sigma", type=float, default=EventSettings.sigma)
    ev.add_argument("--np-min", type=int, help="EANMPC's lower horizon (default ceil(sigma))")
    ev.add_argument("--np-max", type=int, default=EventSettings.Np_max)
    ev.add_argument("--t-min", type=float, help="minimum inter-event time, s (default h)")
    ev.add_argument("--apply", choices=APPLY, default="hold",
                    help="between events: hold the input, or apply the stored plan")
    ev.add_argument("--send", choices=SEND, default="every-sample",
                    help="between events: send the held command every sample, or nothing "
                    "(send-on-event; docs/hovercraft_etmpc.md)")
    ev.add_argument("--du-from-1", action="store_true",
                    help="no rate penalty on the first move (Eq. 10 sums du from i = 1)")
    ev.add_argument("--terminal-eps", action="store_true",
                    help="hard terminal set ||y_N - y_ref||_P <= eps (eps: calibration)")
    return ap


def _event_controller(args: argparse.Namespace, settings: NmpcSettings,
                      ref) -> EventTriggeredNMPC:
    # deferred: the calibration reader imports mcap, which a DMPC run does not need
    from controllers.hovercraft.calibrate import load_calibration

    cal = (load_calibration(args.calibration) if args.calibration
           else {"mu": 0.0, "L_p": 0.0, "eps": 0.0})
    if args.terminal_eps:
        if not cal["eps"] > 0.0:
            raise ValueError("--terminal-eps needs a calibration file with eps > 0")
        settings = replace(settings, terminal_eps=cal["eps"])
    ev = EventSettings(mode=args.mode, sigma=args.sigma, mu=cal["mu"], L_p=cal["L_p"],
                       eps=cal["eps"], t_min=args.t_min, Np_min=args.np_min,
                       Np_max=args.np_max, apply=args.apply)
    return EventTriggeredNMPC(settings, ev, load_params(), ref)


def main(argv: list[str] | None = None) -> int:
    """Serve the MAVLink link until the plant ends the run; 2 (one line) on a bad argument."""
    args = _parser().parse_args(argv)

    def make_step() -> Step:
        ref = parse_reference(args.reference)
        settings = NmpcSettings(h=args.period, Np=args.horizon, solver=args.solver,
                                qp_solver=args.qp, du_from_1=args.du_from_1)
        if args.mode is None:
            return _legacy_step(HovercraftNMPC(settings, load_params(), ref))
        return _event_step(_event_controller(args, settings, ref),
                           on_event=args.send == "on-event")

    return serve_mavlink(PROG, args, make_step)


class _LegacyStep:
    """Today's DMPC and telemetry (solve_ms, status, iters each sample): the shipped
    scenarios' logs stay as they were. `prepare` is the RTI's preparation phase, which the
    serve loop runs after each answer (`HovercraftNMPC.prepare`: the same numbers)."""

    def __init__(self, nmpc: HovercraftNMPC) -> None:
        self._nmpc = nmpc
        self.prepare = nmpc.prepare

    def __call__(self, t: float, signals: dict[str, float]) -> tuple[dict[str, float], dict]:
        u, info = self._nmpc.make_step(t, np.array([signals[k] for k in STATE]))
        code = hovercraft_code(info["status"])  # NAMED_VALUE_FLOAT "status"
        telemetry = {"solve_ms": info["solve_ms"], "status": code, "iters": info["iters"]}
        return {"tau_u": float(u[0]), "tau_r": float(u[1])}, telemetry


def _legacy_step(nmpc: HovercraftNMPC) -> Step:
    """The DMPC's step (`_LegacyStep`)."""
    return _LegacyStep(nmpc)


def _event_step(ctrl: EventTriggeredNMPC, on_event: bool = False) -> Step:
    """Per sample: event, horizon, deviation, eta, step_ms (the whole step) and check_us
    (the trigger check); per event only: solve_ms, status, iters (NAMED_VALUE_FLOAT names,
    10 characters at most). `on_event`: between events nothing at all (no command, no
    telemetry: the endpoint holds)."""
    def step(t: float, signals: dict[str, float]) -> tuple[dict[str, float] | None, dict]:
        t0 = time.perf_counter()
        u, info = ctrl.make_step(t, np.array([signals[k] for k in STATE]))
        if on_event and not info["event"]:
            return None, {}
        telemetry = {"event": float(info["event"]), "horizon": float(info["horizon"]),
                     "deviation": info["deviation"], "eta": info["eta"],
                     "check_us": info["check_us"]}
        if info["event"]:
            telemetry.update(solve_ms=info["solve_ms"], status=hovercraft_code(info["status"]),
                             iters=info["iters"])
        telemetry["step_ms"] = 1e3 * (time.perf_counter() - t0)
        return {"tau_u": float(u[0]), "tau_r": float(u[1])}, telemetry
    return step


if __name__ == "__main__":
    sys.exit(main())
