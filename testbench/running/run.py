"""One run, start to finish: plant, link, controller process, loop, log, metrics, verdict.

Everything the run opens is closed in `finally` blocks, in reverse order, so a failing run
still leaves a readable log and a result.json that says why.
"""

from __future__ import annotations

import json
import platform
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from hil import transports
from hil.binding import Binding, load_binding
from hil.errors import ConfigError, ControllerError, HilError, LinkTimeout, Problem
from hil.fmu.plant import FmuPlant
from hil.plant_port import PlantPort
from testbench.log import schemas as ls
from testbench.log.writer import RunLogWriter
from testbench.results.metrics import TELEMETRY, compute_metrics
from testbench.results.verdict import judge
from testbench.running.controller_faults import schedule
from testbench.running.controller_process import ControllerProcess, expand_command
from testbench.running.failsafe import Failsafe
from testbench.running.loop import LoopParts, LoopSettings, LoopStats, PlantLoop
from testbench.running.plant_setup import resolve_fmu, start_values
from testbench.running.recorder import Recorder
from testbench.running.transport import link_name, open_transport
from testbench.scenario.faults import check_tunable
from testbench.scenario.schema import Scenario


@dataclass
class RunOutcome:
    result: dict
    out_dir: Path

    @property
    def exit_code(self) -> int:
        return 0 if self.result["verdict"] == "pass" else 1


def load_reference(scenario: Scenario):
    """The reference the tracking metrics use: a named one, or what the controller reports
    (`source = "telemetry"`: ref_x, ref_y, ref_z, ref_psi per sample)."""
    if scenario.reference.get("source") == TELEMETRY:
        return TELEMETRY
    if not scenario.reference.get("name"):
        return None
    from controllers.references import reference

    params = {k: v for k, v in scenario.reference.items() if k != "name"}
    try:
        return reference(scenario.reference["name"], **params)
    except (ValueError, TypeError) as exc:
        raise ConfigError([Problem(str(scenario.path), "reference", scenario.reference,
                                   str(exc))]) from None


def reference_arg(scenario: Scenario) -> str:
    """The reference as one command-line word: name[:key=value,...]."""
    ref = {k: v for k, v in scenario.reference.items() if k != "source"}
    name = ref.pop("name", "")
    return name + (":" + ",".join(f"{k}={v}" for k, v in ref.items()) if ref else "")


def run_scenario(scenario: Scenario, out_dir: Path, external: bool = False,
                 say=print) -> RunOutcome:
    """Run one scenario into `out_dir`; config errors raise before anything starts."""
    binding = scenario.binding or load_binding(scenario.plant.binding)  # read once, by the loader
    fmu_path = resolve_fmu(binding, scenario.plant.fmi_version)
    reference = load_reference(scenario)
    plant = FmuPlant(fmu_path, binding)
    try:
        values = start_values(scenario, binding, plant)
        problems = check_tunable(scenario.faults.events, binding, plant.md, str(scenario.path))
        if problems:
            raise ConfigError(problems)
        out_dir.mkdir(parents=True, exist_ok=True)
        return _run(scenario, binding, plant, values, reference, out_dir, external, say)
    finally:
        plant.close()


def _run(scenario, binding, plant, values, reference, out_dir, external, say) -> RunOutcome:
    wall_t0 = time.monotonic()
    log_path = out_dir / "log.mcap"
    writer = RunLogWriter(log_path, flush_period_s=scenario.log_flush_period_s,
                          wall_t0=wall_t0)
    controller: ControllerProcess | None = None
    stats, error, pid, transport_stats = LoopStats(), "", None, {}
    try:
        _write_header(writer, scenario, plant, binding)
        recorder = Recorder(writer, link_name(binding), wall_t0)
        plant.setup(values)
        with open_transport(scenario, binding, plant, recorder, out_dir) as tr:
            if external:
                say(f"waiting for an external controller at {tr.address} "
                    f"(binding {binding.path})")
            else:
                controller = _start_controller(scenario, binding, tr.address, out_dir)
                pid = controller.pid
                recorder.event(0.0, "controller_started", f"controller pid {pid}",
                               level=ls.LOG_INFO, pid=pid, argv=controller.argv)
            try:
                _handshake(tr.port, scenario, controller)
                loop = PlantLoop(plant, tr.port, tr.link, recorder, _loop_settings(scenario),
                                 _loop_parts(scenario, controller, plant, values))
                stats = loop.stats  # what it got through, should it raise
                loop.run()
            except (LinkTimeout, ControllerError) as exc:
                error = str(exc)
                recorder.event(0.0, "abort", error, level=ls.LOG_ERROR)
            finally:
                if controller is not None:
                    controller.stop()
        transport_stats = tr.stats
    except HilError as exc:
        error = str(exc)
    except Exception as exc:  # a bug must not lose the run: error verdict, log kept
        (out_dir / "error.txt").write_text(traceback.format_exc())
        error = f"internal error: {exc!r} (traceback in {out_dir / 'error.txt'})"
    finally:
        writer.close()
    if controller is not None and (error or stats.aborted):
        tail = controller.tail()
        if tail:
            error = (error or stats.aborted) + f"\ncontroller output (last lines):\n{tail}"
    try:
        result = _result(scenario, binding, log_path, reference, stats, error, pid)
    except Exception as exc:  # metrics must not lose the run either
        (out_dir / "error.txt").write_text(traceback.format_exc())
        result = _result(scenario, binding, log_path, reference, stats,
                         error or f"internal error computing metrics: {exc!r}", pid,
                         with_metrics=False)
    result["transport"] = {"kind": binding.transport, **transport_stats}
    result["fmu_log"] = plant.log_messages
    result["fmu_log_dropped"] = plant.log_dropped  # past LOG_LIMIT: counted, not kept
    result["fmu_warnings"] = plant.warnings
    (out_dir / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    return RunOutcome(result, out_dir)


def _write_header(writer: RunLogWriter, scenario: Scenario, plant: FmuPlant,
                  binding: Binding) -> None:
    import fmpy

    writer.metadata(ls.METADATA_RUN, {
        "scenario": scenario.name, "seed": str(scenario.seed), "clock": scenario.clock,
        "transport": binding.transport, "fmu": str(plant.fmu_path),
        "fmi_version": str(plant.version), "fmu_kind": plant.kind,
        "python": platform.python_version(), "fmpy": fmpy.__version__,
        "controller_period": str(scenario.controller.period),
        "plant_step": str(scenario.plant.step),
    })
    writer.attach(ls.ATTACHMENT_SCENARIO, scenario.text.encode(), "application/toml")
    writer.attach(ls.ATTACHMENT_MODEL_DESCRIPTION, plant.model_description_xml,
                  "application/xml")
    for name, data, media_type in transports.get(binding.transport).attachments(binding):
        writer.attach(name, data, media_type)


def _start_controller(scenario: Scenario, binding: Binding, address: str,
                      out_dir: Path) -> ControllerProcess:
    argv = expand_command(scenario.controller.command,
                          {"binding": str(binding.path), "reference": reference_arg(scenario),
                           "seed": str(scenario.seed), "period": str(scenario.controller.period),
                           "link": address})
    argv += ["--link", address, "--binding", str(binding.path),
             "--period", str(scenario.controller.period)]
    return ControllerProcess(argv, out_dir / "controller.log")


def _loop_parts(scenario: Scenario, controller: ControllerProcess | None, plant: FmuPlant,
                values: dict[str, float]) -> LoopParts:
    binding = scenario.binding
    failsafe = (Failsafe(scenario.failsafe, list(binding.actuators))
                if scenario.failsafe and binding else None)
    declared = {v.name: v.start for v in plant.md.modelVariables}
    starts = {v: float(values.get(v, declared.get(v) or 0.0))
              for v in scenario.faults.parameter_vars}
    return LoopParts(controller=controller, faults=scenario.faults, parameter_starts=starts,
                     failsafe=failsafe, controller_schedule=schedule(scenario.controller_faults),
                     compute_delay=scenario.compute_delay)


def _handshake(port: PlantPort, scenario: Scenario,
               controller: ControllerProcess | None) -> None:
    """Wait for the controller's HEARTBEAT before the first step (PX4's lockstep rule)."""
    deadline = time.monotonic() + scenario.controller.startup_timeout
    while not port.controller_seen:
        if controller is not None and not controller.alive():
            raise ControllerError(f"controller {controller.exit_reason()} before its first "
                                  f"HEARTBEAT (argv: {' '.join(controller.argv)})")
        if time.monotonic() > deadline:
            raise LinkTimeout(f"no HEARTBEAT from the controller within "
                              f"{scenario.controller.startup_timeout} s "
                              "(controller.startup_timeout)")
        for frame, _ in port.link.intake(0.2):
            port.peek(frame)


def _loop_settings(s: Scenario) -> LoopSettings:
    return LoopSettings(step=s.plant.step, period=s.controller.period, duration=s.duration,
                        clock=s.clock, response_timeout=s.controller.response_timeout,
                        heartbeat_period=1.0 / s.link.heartbeat_hz,
                        realtime_factor=s.realtime_factor)


def _result(scenario, binding, log_path, reference, stats: LoopStats, error: str,
            pid,
            with_metrics: bool = True) -> dict:
    limits = {s.name: s.limits for s in binding.actuators.values()}
    metrics = {}
    if with_metrics and log_path.exists():
        metrics = compute_metrics(log_path, reference, scenario.controller.period,
                                  scenario.clock, limits, scenario.realtime_factor)
    verdict, reasons = judge(scenario, metrics, stats, error)
    rtf = stats.sim_s / stats.wall_s if stats.wall_s > 0 else 0.0
    return {
        "scenario": scenario.name, "scenario_path": str(scenario.path), "verdict": verdict,
        "reasons": reasons, "seed": scenario.seed, "clock": scenario.clock,
        "sim_s": stats.sim_s, "wall_s": stats.wall_s, "realtime_factor": rtf,
        "steps": stats.steps, "samples": stats.samples, "commands": stats.commands,
        "metrics": metrics, "controller": {"pid": pid}, "log": str(log_path),
        "failsafe": {"activations": stats.failsafe_activations,
                     "action": scenario.failsafe.action if scenario.failsafe else None,
                     "timeout_s": scenario.failsafe.timeout if scenario.failsafe else None,
                     "windows": stats.failsafe_windows},
    }
