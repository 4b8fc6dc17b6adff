"""One run, start to finish: plant, link, controller process, loop, log, metrics, verdict.

Everything the run opens is closed in `finally` blocks, in reverse order, so a failing run
still leaves a readable log and a result.json that says why.
"""

from __future__ import annotations

import json
import platform
import time
import traceback
from collections.abc import Callable, Iterable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil import transports
from hil.binding import Binding, load_binding
from hil.errors import ConfigError, ControllerError, HilError, LinkTimeout, Problem
from hil.fmu.plant import FmuPlant
from hil.plant_port import PlantPort
from testbench.foxglove.hook import open_views
from testbench.log import schemas as ls
from testbench.log.writer import RunLogWriter
from testbench.results.handover import Handed, MessageTap
from testbench.results.metrics import TELEMETRY, compute_metrics, metrics_from, new_collector
from testbench.results.verdict import judge
from testbench.running.controller_faults import schedule
from testbench.running.controller_process import (  # noqa: F401 - reference_arg re-exported
    CONTROLLER_LOG,
    ControllerProcess,
    EarlyStart,
    controller_argv,
    reference_arg,
)
from testbench.running.failsafe import Failsafe
from testbench.running.interrupt import RunInterrupted, StopSignals
from testbench.running.loop import LoopParts, LoopSettings, LoopStats, PlantLoop
from testbench.running.out_dir import (  # noqa: F401 - RunOutcome re-exported
    OutputError,
    RunOutcome,
    describe,
    is_output_error,
    make_out_dir,
)
from testbench.running.plant_setup import resolve_fmu, start_values
from testbench.running.progress import LOG_CLOSED, RESULT_WRITTEN, RUNNING, ProgressBlock
from testbench.running.recorder import Recorder
from testbench.running.transport import link_name, open_transport
from testbench.scenario.faults import check_tunable, tunable_vars
from testbench.scenario.schema import Scenario
from testbench.timing.done import SampleDone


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


def run_scenario(scenario: Scenario, out_dir: Path, external: bool = False,
                 say=print, handle_signals: bool = False,
                 clear_previous: bool = False,
                 progress: ProgressBlock | None = None,
                 early: EarlyStart | None = None) -> RunOutcome:
    """Run one scenario into `out_dir`; config errors raise before anything starts (and
    before `clear_previous`, from --force, removes a previous run's files).

    `handle_signals` (the `hilbench run` command): SIGINT and SIGTERM end the run as
    `aborted`, with the log closed and result.json written (testbench.running.interrupt).
    Library callers (campaign workers, the pytest plugin) keep their own signal handling.

    `progress`: set by a plant worker (testbench.running.supervisor), the shared block where
    the run says how far it got (simulated time, controller pid, phase); nothing else about
    the run changes.

    `early`: the controller a plant worker started before this (`EarlyStart`); the run
    takes it where it would have started one, or discards it if it stops before."""
    try:
        return _run_scenario(scenario, out_dir, external, say, handle_signals, clear_previous,
                             progress, early)
    finally:
        if early is not None and not early.taken:  # it stopped before it took the controller
            early.discard()
            if progress is not None:  # gone: the supervisor must not signal that pid later
                progress.controller_pid = 0


def _run_scenario(scenario: Scenario, out_dir: Path, external: bool, say,
                  handle_signals: bool, clear_previous: bool,
                  progress: ProgressBlock | None, early: EarlyStart | None) -> RunOutcome:
    binding = scenario.binding or load_binding(scenario.plant.binding)  # read once, by the loader
    fmu_path = resolve_fmu(binding, scenario.plant.fmi_version)
    reference = load_reference(scenario)
    with StopSignals() if handle_signals else nullcontext(None) as signals:
        plant = FmuPlant(fmu_path, binding)
        try:
            values = start_values(scenario, binding, plant)
            problems = check_tunable(scenario.faults.events, binding, plant.md,
                                     str(scenario.path))
            check_plant = getattr(transports.get(binding.transport), "check_plant", None)
            if check_plant is not None:  # e.g. parameters a ground station may set
                problems += check_plant(scenario.link.options, binding,
                                        tunable_vars(plant.md), str(scenario.path))
            if problems:
                raise ConfigError(problems)
            # an early start found no previous run's files: only its own log to keep
            make_out_dir(out_dir, clear=clear_previous and early is None)
            parts = _Parts(scenario, binding, plant, values, reference, out_dir, external, say,
                           progress, early)
            return _run(parts, signals)
        finally:
            plant.close()


@dataclass
class _Parts:
    """What one run is made of, handed down as one object."""

    scenario: Scenario
    binding: Binding
    plant: FmuPlant
    values: dict[str, float]
    reference: Any
    out_dir: Path
    external: bool
    say: Callable[[str], Any]
    progress: ProgressBlock | None = None
    early: EarlyStart | None = None


@dataclass
class _State:
    """What the run found out, whatever way it ended."""

    stats: LoopStats = field(default_factory=LoopStats)
    error: str = ""
    pid: int | None = None
    transport_stats: dict = field(default_factory=dict)
    controller: ControllerProcess | None = None
    output_error: OSError | None = None
    views: Any = None  # the Foxglove topics (and --live server) of the run
    tap: MessageTap | None = None  # the metrics' messages, kept as they are written
    # the loop ended as planned: the controller, told POWEROFF, exits by itself while the
    # metrics are computed, and is reaped after them (`_finish`)
    reap_late: bool = False


def _run(p: _Parts, signals: StopSignals | None) -> RunOutcome:
    wall_t0 = time.monotonic()
    log_path = p.out_dir / "log.mcap"
    try:
        writer = RunLogWriter(log_path, flush_period_s=p.scenario.log_flush_period_s,
                              wall_t0=wall_t0)
    except OSError as exc:
        if not is_output_error(exc):
            raise
        raise OutputError(describe(p.out_dir, exc)) from None
    st = _State(tap=MessageTap(writer))
    _mark(p, RUNNING)
    try:
        if signals is not None:
            signals.arm()
        _drive(p, writer, wall_t0, st, signals)
    except RunInterrupted as exc:
        st.stats.aborted = _interrupted(exc.signame, st.stats, p.scenario)
    except HilError as exc:
        st.error = str(exc)
    except Exception as exc:  # a bug must not lose the run: error verdict, log kept
        if is_output_error(exc):
            st.output_error = exc  # type: ignore[assignment]
        else:
            _save_traceback(p.out_dir)
            st.error = f"internal error: {exc!r} (traceback in {p.out_dir / 'error.txt'})"
    finally:
        if signals is not None:
            signals.disarm()
        _reap(p, st, late=False)  # again, should an interrupt have cut the first one short
        _close_log(writer, st, p)
    if signals is not None and signals.received and not st.stats.aborted:
        st.stats.aborted = _interrupted(signals.received, st.stats, p.scenario)
    if st.output_error is not None:
        _reap(p, st, late=True)
        raise OutputError(describe(p.out_dir, st.output_error) + "; what was written is "
                          f"kept in {p.out_dir}")
    return _finish(p, log_path, st)


def _mark(p: _Parts, phase: int) -> None:
    """Tell a supervisor how far the run got (nothing in-process)."""
    if p.progress is not None:
        p.progress.phase = phase


def _interrupted(signame: str, stats: LoopStats, scenario: Scenario) -> str:
    return (f"interrupted by {signame} at {stats.sim_s:.6g} s of {scenario.duration:g} s "
            "simulated")


def _close_log(writer: RunLogWriter, st: _State, p: _Parts) -> None:
    """Close the log (indexed); a full disk here is an output error, not a traceback."""
    if st.views is not None:
        st.views.close()  # the --live server, if any
    try:
        writer.close()
        _mark(p, LOG_CLOSED)
    except OSError as exc:
        if st.tap is not None:
            st.tap.drop()
        if not is_output_error(exc):
            raise
        st.output_error = st.output_error or exc


def _save_traceback(out_dir: Path) -> None:
    try:
        (out_dir / "error.txt").write_text(traceback.format_exc())
    except OSError:
        pass  # the verdict still names the error


def _drive(p: _Parts, writer: RunLogWriter, wall_t0: float, st: _State,
           signals: StopSignals | None) -> None:
    """Header, transport, controller, handshake and loop: the part a signal may cut short
    (after the loop a signal is only noted: closing the transport is not interrupted)."""
    scenario, binding = p.scenario, p.binding
    _write_header(writer, scenario, p.plant, binding)
    recorder = Recorder(writer, link_name(binding), wall_t0)
    if st.tap is not None and st.tap.active:  # the metrics gather as the run goes, in the
        st.tap.collect(new_collector(getattr(scenario, "tracking", None)))  # answer waits
        recorder.idle = st.tap.advance
    recorder.fox = st.views = open_views(writer, scenario, binding, p.reference)
    early = p.early if p.early is not None and not p.external else None
    if early is not None:
        st.controller = early.take()  # from here the run stops it, as one it started
    with open_transport(scenario, binding, p.plant, recorder, p.out_dir,
                        prebound=early.link if early is not None else None) as tr:
        if p.external:
            p.say(f"waiting for an external controller at {tr.address} "
                  f"(binding {binding.path})")
        else:
            if early is not None:  # started by the worker: it may say BOOT now
                assert st.controller is not None
                st.controller.release()
            else:
                st.controller = _start_controller(scenario, binding, tr.address, p.out_dir)
            st.pid = st.controller.pid
            if p.progress is not None:  # the supervisor stops it should this process die
                p.progress.controller_pid = st.pid
            recorder.event(0.0, "controller_started", f"controller pid {st.pid}",
                           level=ls.LOG_INFO, pid=st.pid, argv=st.controller.argv)
        try:
            # the FMU is set up while the controller starts (its imports and solver build
            # take longer): the two start-ups overlap instead of adding up
            p.plant.setup(p.values)
            _handshake(tr.port, scenario, st.controller)
            parts = _loop_parts(scenario, st.controller, p.plant, p.values)
            parts.progress = p.progress
            loop = PlantLoop(p.plant, tr.port, tr.link, recorder, _loop_settings(scenario),
                             parts)
            st.stats = loop.stats  # what it got through, should it raise
            loop.run()
            if signals is not None:
                signals.disarm()
            st.reap_late = not st.stats.aborted
        except (LinkTimeout, ControllerError) as exc:
            st.error = str(exc)
            recorder.event(0.0, "abort", str(exc), level=ls.LOG_ERROR)
        finally:
            recorder.end_defer()  # held records (e.g. the loop's clean-up raised) written now
            _reap(p, st, late=False)
    st.transport_stats = tr.stats


def _stop_controller(p: _Parts, st: _State) -> None:
    """Stop and reap the controller; once it is gone the supervisor must not signal its
    process group any more (the id may be another process's by then)."""
    assert st.controller is not None
    st.controller.stop()
    if p.progress is not None and not st.controller.alive():
        p.progress.controller_pid = 0


def _reap(p: _Parts, st: _State, late: bool) -> None:
    """Stop the controller now (`late` False: unless the run ended as planned) or after
    the metrics (`late` True: only then)."""
    if st.controller is not None and st.reap_late == late:
        _stop_controller(p, st)


def _finish(p: _Parts, log_path: Path, st: _State) -> RunOutcome:
    """Metrics, verdict and result.json (a full disk here is one clear line, exit 1)."""
    error, stats, controller = st.error, st.stats, st.controller
    if controller is not None and (error or stats.aborted):
        tail = controller.tail()
        if tail:  # the controller's last words go with what ended the run
            said = f"\ncontroller output (last lines):\n{tail}"
            if error:
                error += said
            else:
                stats.aborted += said
    args = (p.scenario, p.binding, log_path, p.reference, stats)
    try:  # the metrics from the messages handed over, not from reading the log back
        rest = st.tap.rest() if st.tap is not None else None
        collected, messages = rest if rest is not None else (None, None)
        result = build_result(*args, error, st.pid, messages=messages, collected=collected)
    except Exception as exc:  # metrics must not lose the run either
        _save_traceback(p.out_dir)
        result = build_result(*args, error or f"internal error computing metrics: {exc!r}",
                              st.pid, with_metrics=False)
    finally:
        _reap(p, st, late=True)  # it exited while the metrics were computed
    result["transport"] = {"kind": p.binding.transport, **st.transport_stats}
    result["fmu_log"] = p.plant.log_messages
    result["fmu_log_dropped"] = p.plant.log_dropped  # past LOG_LIMIT: counted, not kept
    result["fmu_warnings"] = p.plant.warnings
    try:
        (p.out_dir / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    except OSError as exc:
        if not is_output_error(exc):
            raise
        raise OutputError(describe(p.out_dir, exc) + f"; the log is kept in {log_path}") \
            from None
    _mark(p, RESULT_WRITTEN)
    return RunOutcome(result, p.out_dir)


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
    return ControllerProcess(controller_argv(scenario, binding.path, address),
                             out_dir / CONTROLLER_LOG, sample_done=scenario.clock == "lockstep")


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
                     compute_delay=scenario.compute_delay,
                     sample_done=SampleDone(controller.done_fd)
                     if controller is not None and controller.done_fd is not None else None)


def _handshake(port: PlantPort, scenario: Scenario,
               controller: ControllerProcess | None) -> None:
    """Wait for the controller's HEARTBEAT before the first step (PX4's lockstep rule)."""
    deadline = time.monotonic() + scenario.controller.startup_timeout
    warm: Callable[[], None] | None = _warm_metrics
    while not port.controller_seen:
        if controller is not None and not controller.alive():
            raise ControllerError(f"controller {controller.exit_reason()} before its first "
                                  f"HEARTBEAT (argv: {' '.join(controller.argv)})")
        if time.monotonic() > deadline:
            raise LinkTimeout(f"no HEARTBEAT from the controller within "
                              f"{scenario.controller.startup_timeout} s "
                              "(controller.startup_timeout)")
        for frame, _ in port.link.intake(0.0 if warm is not None else 0.2):
            port.peek(frame)
        if warm is not None:
            if not port.controller_seen:  # nothing yet: the controller is still starting
                warm()
            warm = None


def _warm_metrics() -> None:
    """What the metrics after the loop would import (numpy.ma, for `np.unique`: 0.01-0.03 s
    of CPU, more wall on a loaded machine), loaded while the plant waits for its controller
    instead of on the way to the exit."""
    import numpy.ma  # noqa: F401


def _loop_settings(s: Scenario) -> LoopSettings:
    return LoopSettings(step=s.plant.step, period=s.controller.period, duration=s.duration,
                        clock=s.clock, response_timeout=s.controller.response_timeout,
                        heartbeat_period=1.0 / s.link.heartbeat_hz,
                        realtime_factor=s.realtime_factor,
                        apply_at_arrival=s.apply_commands == "at_arrival",
                        priority=s.realtime_priority)


def build_result(scenario, binding, log_path, reference, stats: LoopStats, error: str,
                 pid, with_metrics: bool = True,
                 messages: Iterable[Handed] | None = None, collected: Any = None) -> dict:
    """result.json's content (the metrics, the verdict); also what a supervisor writes for a
    worker that died (testbench.running.crash). The metrics come from `messages` (the log's
    messages as the run wrote them: testbench.results.handover; `collected`: what the
    metrics gathered from the ones before them during the run) or, without them, from the
    log read back; the two are the same numbers."""
    limits = {s.name: s.limits for s in binding.actuators.values()}
    metrics = {}
    given = (scenario.controller.period, scenario.clock, limits, scenario.realtime_factor,
             getattr(scenario, "tracking", None))
    if with_metrics and messages is not None:
        metrics = metrics_from(messages, reference, *given, collected=collected)
    elif with_metrics and log_path.exists():
        metrics = compute_metrics(log_path, reference, *given)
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
