"""Scenario files: TOML in, a validated Scenario out, every problem named at once.

A problem names the file, the dotted key, the value found and what was expected, so a user
fixes a scenario in one pass.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from hil import transports
from hil.binding import Binding, load_binding
from hil.errors import ConfigError
from hil.faults import FaultSet
from hil.impair import ImpairmentSpec
from hil.toml_file import path_problem, read_toml
from hil.transports.base import LinkSpec
from testbench.results.criteria import CRITERIA  # re-exported: the keys a scenario takes
from testbench.running.controller_faults import ComputeDelay, ControllerFault
from testbench.running.controller_process import MAX_ARGS, command_problem
from testbench.running.failsafe import FailsafeSpec
from testbench.scenario.faults import parse_faults
from testbench.scenario.impairments import (
    parse_controller_faults,
    parse_failsafe,
    parse_impairments,
)
from testbench.scenario.names import sanitise
from testbench.scenario.problems import Problems, is_number
from testbench.scenario.reference import (  # noqa: F401 - REFERENCE_SOURCES re-exported
    REFERENCE_SOURCES,
    Tracking,
    check_signals,
    parse_criteria,
    parse_reference,
)
from testbench.scenario.thrusters import ThrusterConfig, parse_thruster_config
from testbench.scenario.timing import parse_priority, parse_timing

CLOCKS = ("lockstep", "realtime")
MAX_DURATION_S = 7 * 24 * 3600.0  # a week of simulated time
MAX_STEPS = 10**9  # plant steps of one run (duration / plant.step)
MAX_TIMEOUT_S = 3600.0  # controller start-up and response timeouts
MAX_RATE_HZ = 1000.0  # heartbeat rate
MAX_REALTIME_FACTOR = 1000.0
MIN_MEMORY_LIMIT_MB, MAX_MEMORY_LIMIT_MB = 64.0, float(1 << 24)  # [run] memory_limit_mb


@dataclass(frozen=True)
class PlantConfig:
    binding: Path
    step: float = 0.005
    fmi_version: int | None = None
    parameters: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ControllerConfig:
    command: tuple[str, ...]
    period: float = 0.1
    startup_timeout: float = 60.0
    response_timeout: float = 5.0
    requires: tuple[str, ...] = ()  # signals the controller's message contract needs
    link: str = ""  # the controller's end of the link, if not the plant's address


@dataclass(frozen=True)
class LinkConfig:
    transport: str = ""  # empty: the binding's
    address: str = "auto"
    heartbeat_hz: float = 1.0
    signing_key: Path | None = None
    identity: dict = field(default_factory=dict)  # [link.identity], checked by the transport
    ground: dict = field(default_factory=dict)  # [link.ground], checked by the transport
    options: dict = field(default_factory=dict)  # what the transport made of them


@dataclass(frozen=True)
class Scenario:
    path: Path
    text: str
    name: str
    duration: float
    clock: str
    seed: int
    plant: PlantConfig
    controller: ControllerConfig
    link: LinkConfig
    reference: dict = field(default_factory=dict)
    criteria: dict[str, float] = field(default_factory=dict)
    realtime_factor: float = 1.0
    log_flush_period_s: float = 0.25
    can_formats: tuple[str, ...] = ("log",)  # frame logs of a CAN run: can.log, can.asc, ...
    memory_limit_mb: float = 0.0  # [run]: the plant worker's address-space limit; 0: none
    description: str = ""
    binding: Binding | None = None
    impair: dict[str, ImpairmentSpec] = field(default_factory=dict)
    faults: FaultSet = field(default_factory=FaultSet)
    controller_faults: tuple[ControllerFault, ...] = ()
    compute_delay: ComputeDelay | None = None
    failsafe: FailsafeSpec | None = None
    thrusters: ThrusterConfig = field(default_factory=ThrusterConfig)
    tracking: Tracking = field(default_factory=Tracking)  # [reference.signals]
    apply_commands: str = "at_step"  # [timing]: at_step | at_arrival (realtime's default)
    realtime_priority: int = 0  # [realtime] priority: SCHED_FIFO level, 0 = normal scheduler

    @property
    def samples(self) -> int:
        return int(round(self.duration / self.controller.period))


def load_scenario(path: str | Path, overrides: dict | None = None) -> Scenario:
    """Parse and validate; `overrides` come from the command line (clock, seed, duration,
    and `--set` keys: dotted, checked by the caller against the campaign keys)."""
    path = Path(path)
    file = str(path)
    text, doc = read_toml(path, "scenario file")
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    for key, v in given.items():
        _set_dotted(doc, key, v)
    if given:  # the log's copy of the scenario is what ran, not what the file says
        import tomli_w

        text = (f"# {path} with command-line overrides: "
                + ", ".join(f"{k} = {v!r}" for k, v in given.items())[:2000].replace("\n", " ")
                + "\n" + tomli_w.dumps(doc))
    c = Problems(file)
    top = {"name", "description", "duration", "clock", "seed", "plant", "controller", "link",
           "reference", "criteria", "realtime", "log", "actuator_faults", "sensor_faults",
           "events", "controller_faults", "failsafe", "thruster_nodes", "thruster_faults",
           "run", "timing"}
    c.unknown(doc, top, what="top-level keys")
    seed = doc.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        c.bad("seed", seed, "a non-negative integer")
        seed = 0
    scenario = Scenario(
        path=path.resolve(), text=text, name=sanitise(c.string(doc, "name", path.stem),
                                                      "scenario"),
        description=str(doc.get("description", "")),
        duration=c.number(doc, "duration", hi=MAX_DURATION_S, positive=True),
        clock=c.choice(doc, "clock", CLOCKS, "lockstep"), seed=seed,
        plant=_plant(c, doc, path), controller=_controller(c, doc, path),
        link=_link(c, doc, path),
        criteria=parse_criteria(c, doc, CRITERIA),
        realtime_factor=c.number(c.table(doc, "realtime", {"factor", "priority"},
                                         required=False),
                                 "realtime.factor", 1.0, hi=MAX_REALTIME_FACTOR,
                                 positive=True),
        log_flush_period_s=c.number(c.table(doc, "log", {"flush_period_s", "can_formats"},
                                            required=False),
                                    "log.flush_period_s", 0.25, lo=0.01, hi=10.0),
        can_formats=_can_formats(c, doc),
        memory_limit_mb=_memory_limit(c, doc),
    )
    reference, tracking = parse_reference(c, doc, path.parent)
    scenario = _faults(c, doc, replace(scenario, reference=reference, tracking=tracking))
    scenario = replace(scenario, apply_commands=parse_timing(c, doc, scenario.clock),
                       realtime_priority=parse_priority(c, doc))
    if scenario.binding is not None:
        check_signals(c, tracking, scenario.criteria, scenario.binding.path,
                      scenario.binding.state)
    _cross_checks(c, scenario)
    if c.problems:
        raise ConfigError(c.problems)
    return scenario


def _set_dotted(doc: dict, key: str, value: object) -> None:
    """Set `a.b.c` (tables created on the way; a number indexes an existing array)."""
    *parts, last = key.split(".")
    node: object = doc
    for part in parts:
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict):
            if not isinstance(node.get(part), dict | list):
                node[part] = {}
            node = node[part]
    if isinstance(node, list) and last.isdigit() and int(last) < len(node):
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value


def _memory_limit(c: Problems, doc: dict) -> float:
    """`[run] memory_limit_mb`: the plant worker's address space (RLIMIT_AS), so an FMU that
    leaks ends as an `error` run; 0 (the default) is no limit."""
    table = c.table(doc, "run", {"memory_limit_mb"}, required=False)
    value = c.number(table, "run.memory_limit_mb", 0.0, lo=0.0, hi=MAX_MEMORY_LIMIT_MB)
    if 0.0 < value < MIN_MEMORY_LIMIT_MB:
        c.bad("run.memory_limit_mb", value, f"0 (no limit) or at least {MIN_MEMORY_LIMIT_MB} "
              "MB (a Python process with an FMU needs more)")
        return 0.0
    return value


def _can_formats(c: Problems, doc: dict) -> tuple[str, ...]:
    """`[log] can_formats`: the frame logs a CAN run writes as frames pass (python-can's
    writers: candump `log`, Vector `asc`, `blf`, `csv`)."""
    table = doc.get("log", {})
    if not isinstance(table, dict) or "can_formats" not in table:
        return ("log",)  # the default: python-can (0.06 s) is not imported for it
    from hil.transports.can.frame_log import FORMATS

    value = table["can_formats"]
    if (not isinstance(value, list) or not value
            or not all(isinstance(v, str) and v in FORMATS for v in value)):
        c.bad("log.can_formats", value, f"a non-empty list of {list(FORMATS)}")
        return ("log",)
    return tuple(dict.fromkeys(value))


def _faults(c: Problems, doc: dict, s: Scenario) -> Scenario:
    """Impairments, faults and the failsafe; signal names are checked against the binding."""
    binding = None
    if s.plant.binding.exists():
        try:
            binding = load_binding(s.plant.binding)
        except ConfigError as exc:
            c.problems += exc.problems
    base = s.path.parent
    link = doc.get("link", {}) if isinstance(doc.get("link", {}), dict) else {}
    impair = parse_impairments(link, c.file, base, c.problems)
    cfaults, delay = parse_controller_faults(doc, c.file, base, c.problems)
    if delay is not None and s.clock != "lockstep":
        c.bad("controller_faults", "compute_delay", "clock = 'lockstep' (in realtime the "
              "controller's compute time is real)")
    failsafe, faults = None, FaultSet()
    if binding is not None:
        failsafe = parse_failsafe(doc, c.file, list(binding.actuators), c.problems)
        faults, problems = parse_faults(doc, c.file, binding, s.seed)
        c.problems += problems
    if binding is not None and s.link.transport and s.link.transport != binding.transport:
        c.bad("link.transport", s.link.transport,
              f"the binding's transport '{binding.transport}' ({binding.path})")
    if binding is not None:
        s = replace(s, link=replace(s.link, transport=binding.transport))
    _check_address(c, s.link.address, binding.transport if binding is not None else None)
    if binding is not None:
        s = _link_options(c, s, binding.transport, tuple(binding.parameters))
    thrusters = ThrusterConfig()
    if binding is not None and binding.transport == "can":
        thrusters, problems = parse_thruster_config(
            doc, c.file, n_nodes=len(binding.actuators),
            thrust_max=float(s.plant.parameters.get("thrust_max", 500.0)))
        c.problems += problems
    elif "thruster_nodes" in doc or "thruster_faults" in doc:
        c.bad("thruster_faults", doc.get("thruster_faults", doc.get("thruster_nodes")),
              "a CAN plant (thruster nodes exist on a binding with transport = 'can')")
    return replace(s, binding=binding, impair=impair, faults=faults, thrusters=thrusters,
                   controller_faults=cfaults, compute_delay=delay, failsafe=failsafe)


def _resolve(path: Path, rel: str) -> Path:
    """Relative paths are tried against the scenario's folder, then the working directory."""
    p = Path(rel)
    if p.is_absolute():
        return p
    for base in (path.parent, Path.cwd()):
        if _exists(base / p):
            return (base / p).resolve()
    return (path.parent / p).resolve()


def _exists(p: Path, file: bool = False) -> bool:
    """Whether `p` exists (is a file); a path the OS refuses (too long) does not."""
    try:
        return p.is_file() if file else p.exists()
    except (OSError, ValueError):
        return False


def _plant(c: Problems, doc: dict, path: Path) -> PlantConfig:
    t = c.table(doc, "plant", {"binding", "step", "fmi_version", "parameters"})
    rel = c.string(t, "plant.binding", "binding.toml")
    bad = path_problem(rel)
    if bad is not None:
        c.bad("plant.binding", rel[:200], f"the path of a binding file: {bad}")
        rel = "binding.toml"
    binding = _resolve(path, rel)
    if "binding" in t and bad is None and not _exists(binding):
        c.bad("plant.binding", t["binding"], "an existing binding file")
    fmi = t.get("fmi_version")
    if fmi is not None and fmi not in (2, 3):
        c.bad("plant.fmi_version", fmi, "2 or 3")
        fmi = None
    params = t.get("parameters", {})
    if not isinstance(params, dict):
        c.bad("plant.parameters", params, "a table of name = number")
        params = {}
    for k, v in params.items():
        if not is_number(v):
            c.bad(f"plant.parameters.{k}", v, "a finite number")
    return PlantConfig(binding=binding, step=c.number(t, "plant.step", 0.005, lo=1e-6, hi=10.0),
                       fmi_version=fmi, parameters={k: float(v) for k, v in params.items()
                                                    if is_number(v)})


def _controller(c: Problems, doc: dict, path: Path) -> ControllerConfig:
    t = c.table(doc, "controller", {"command", "period", "startup_timeout", "response_timeout",
                                    "requires", "link"})
    requires = t.get("requires", [])
    if not isinstance(requires, list) or not all(isinstance(r, str) for r in requires):
        c.bad("controller.requires", requires, "a list of signal names")
        requires = []
    return ControllerConfig(
        command=_command(c, t.get("command"), path),
        period=c.number(t, "controller.period", 0.1, lo=1e-4, hi=60.0),
        startup_timeout=c.number(t, "controller.startup_timeout", 60.0, hi=MAX_TIMEOUT_S,
                                 positive=True),
        response_timeout=c.number(t, "controller.response_timeout", 5.0, hi=MAX_TIMEOUT_S,
                                  positive=True),
        requires=tuple(requires), link=_short_string(c, t, "controller.link"))


def _short_string(c: Problems, t: dict, key: str) -> str:
    value = t.get(key.rpartition(".")[2], "")
    if not isinstance(value, str) or "\0" in value or len(value) > 256:
        c.bad(key, value if not isinstance(value, str) else value[:200],
              "a string of at most 256 characters")
        return ""
    return value


def _command(c: Problems, command: object, path: Path) -> tuple[str, ...]:
    """`controller.command`: argv, each word checked (`command_problem`); a word that names
    a file in the scenario's folder (`./ctl.py`, `ctl/run.sh`) becomes its absolute path, as
    `plant.binding` does. Options, the module after `-m` and words with placeholders stay."""
    if (not isinstance(command, list) or not command or len(command) > MAX_ARGS
            or not all(isinstance(a, str) for a in command)):
        c.bad("controller.command", command if not isinstance(command, list)
              else command[:8], f"a non-empty list of strings (argv, at most {MAX_ARGS} words)")
        return ("true",)
    ok = True
    for i, arg in enumerate(command):
        bad = command_problem(arg)
        if bad is not None:
            c.bad(f"controller.command[{i}]", arg[:200], bad)
            ok = False
    return resolve_command(command, path.parent) if ok else ("true",)


def resolve_command(command: list[str], folder: Path) -> tuple[str, ...]:
    """Words of a command that name an existing file relative to `folder` -> absolute paths;
    options, the module after `-m`, words with placeholders and other words stay."""
    out = []
    for i, arg in enumerate(command):
        after_m = i > 0 and command[i - 1] == "-m"
        if (after_m or not arg or arg.startswith("-") or "{" in arg
                or Path(arg).is_absolute()):
            out.append(arg)
            continue
        local = folder / arg
        out.append(str(local.resolve()) if _exists(local, file=True) else arg)
    return tuple(out)


def _link(c: Problems, doc: dict, path: Path) -> LinkConfig:
    """`address`: one the binding's transport accepts (checked once the binding is read), or
    "auto" (the transport picks a fresh one per run). The transport is the binding's.
    `signing_key` (a file, relative to the scenario) and `[link.identity]` are the
    transport's to check (`_link_options`)."""
    t = c.table(doc, "link", {"transport", "address", "heartbeat_hz", "impair", "signing_key",
                              "identity", "ground"}, required=False)
    transport = t.get("transport")
    if transport is not None:
        transport = c.one_of("link.transport", transport, transports.names())
    address = t.get("address", "auto")
    if not isinstance(address, str) or not address or "\0" in address or len(address) > 256:
        c.bad("link.address", address if not isinstance(address, str) else address[:200],
              "an address string (at most 256 characters) or 'auto'")
        address = "auto"
    key = None
    if "signing_key" in t:
        raw = _short_string(c, t, "link.signing_key")
        bad = path_problem(raw) if raw else "an empty path"
        if bad is not None:
            c.bad("link.signing_key", raw[:200], f"the path of a key file: {bad}")
        else:
            key = _resolve(path, raw)
    identity = t.get("identity", {})
    if not isinstance(identity, dict):
        c.bad("link.identity", identity, "a table with controller = {...} and plant = {...}")
        identity = {}
    ground = t.get("ground", {})
    if not isinstance(ground, dict):
        c.bad("link.ground", ground, "a table such as { require_armed = true }")
        ground = {}
    return LinkConfig(transport=transport or "", address=address,
                      heartbeat_hz=c.number(t, "link.heartbeat_hz", 1.0, hi=MAX_RATE_HZ,
                                            positive=True), signing_key=key, identity=identity,
                      ground=ground)


def _link_options(c: Problems, s: Scenario, transport: str,
                  parameters: tuple[str, ...] = ()) -> Scenario:
    """The link options only a transport understands (identities, signing, the
    controller's end), checked by it (`check_link`); a transport without link options
    refuses them."""
    given = {k: v for k, v in (("link.signing_key", s.link.signing_key),
                               ("link.identity", s.link.identity or None),
                               ("link.ground", s.link.ground or None),
                               ("controller.link", s.controller.link or None)) if v}
    check = getattr(transports.get(transport), "check_link", None)
    if check is None:
        for key, value in given.items():
            c.bad(key, str(value), f"a transport with link options (the binding's transport "
                  f"'{transport}' has none)")
        return s
    spec = LinkSpec(file=c.file, address=s.link.address, controller_link=s.controller.link,
                    signing_key=s.link.signing_key, identity=s.link.identity,
                    period=s.controller.period, heartbeat_hz=s.link.heartbeat_hz,
                    ground=s.link.ground, parameters=tuple(parameters))
    problems, options = check(spec)
    c.problems += problems
    return replace(s, link=replace(s.link, options=options))


def _check_address(c: Problems, address: str, transport: str | None) -> None:
    """"auto", or an address the binding's transport accepts (any transport's, when the
    binding could not be read)."""
    if address == "auto":
        return
    plugins = [transports.get(n) for n in ([transport] if transport else transports.names())]
    for plugin in plugins:
        try:
            plugin.check_address(address)
            return
        except ValueError:
            continue
    c.bad("link.address", address,
          ", ".join(p.address_help for p in plugins) + " or 'auto'")


def _cross_checks(c: Problems, s: Scenario) -> None:
    period, step = s.controller.period, s.plant.step
    ratio = period / step
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        c.bad("controller.period", period,
              f"a whole multiple of plant.step = {step} (samples are taken at plant steps)")
    if s.duration < period:
        c.bad("duration", s.duration, f"at least one controller period ({period} s)")
    if s.duration / step > MAX_STEPS:
        c.bad("duration", s.duration, f"at most {MAX_STEPS:g} plant steps "
              f"(plant.step = {step} s: at most {MAX_STEPS * step:g} s)")
