"""Real processes around one MAVLink run: hilbench, the controller, ground stations and
spoofers (`actors.py`), each its own OS process on loopback."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.ports import free_port  # noqa: F401 - the tests here import it from this module

ROOT = Path(__file__).parents[3]
BINDING = ROOT / "fmus" / "hovercraft" / "binding.toml"




class Bench:
    """`hilbench run` in its own process; its output collected by a thread."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "testbench.cli", "run", *args],
                                     cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_for(self, text: str, timeout: float = 120.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in self.lines:
                if text in line:
                    return line
            assert self.proc.poll() is None or any(text in x for x in self.lines), \
                "".join(self.lines)
            time.sleep(0.05)
        raise AssertionError(f"{text!r} not printed: {''.join(self.lines)}")

    def finish(self, timeout: float = 180.0) -> str:
        self.proc.wait(timeout=timeout)
        self._t.join(timeout=5)
        return "".join(self.lines)

    def stop(self, timeout: float = 30.0) -> None:
        """End the run if it still goes (SIGTERM: hilbench stops its controller and logs the
        run as aborted; SIGKILL if it does not end in ``timeout`` s)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._t.join(timeout=5)


def actor(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tests.transports.mavlink.actors", *args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def actor_result(proc: subprocess.Popen, timeout: float = 120.0) -> dict:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def controller(link: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "controllers.hovercraft", "--link", link,
                             "--binding", str(BINDING), "--reference", "case1", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def udp_port_of(pid: int, timeout: float = 60.0) -> int:
    """The local port of the UDP socket process `pid` holds (from /proc)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        inodes = set()
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                try:
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                except OSError:
                    continue
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            pass
        for table in ("/proc/net/udp", "/proc/net/udp6"):
            try:
                rows = Path(table).read_text().splitlines()[1:]
            except OSError:
                continue
            for row in rows:
                cols = row.split()
                if cols[9] in inodes:
                    return int(cols[1].rpartition(":")[2], 16)
        time.sleep(0.1)
    raise AssertionError(f"no UDP socket in process {pid}")


@pytest.fixture
def scenario(tmp_path):
    """A copy of scenarios/hovercraft_case1.toml with lines replaced and text appended."""

    def make(replace: dict[str, str] | None = None, append: str = "") -> Path:
        text = (ROOT / "scenarios" / "hovercraft_case1.toml").read_text()
        text = text.replace('"../fmus', f'"{ROOT}/fmus')
        for old, new in (replace or {}).items():
            assert old in text, old
            text = text.replace(old, new)
        path = tmp_path / f"s{len(list(tmp_path.glob('*.toml')))}.toml"
        path.write_text(text + append)
        return path

    return make


MavsdkBody = Callable[[Any, Any], Awaitable[dict]]  # (mavsdk.asyncio.Mavsdk, System) -> dict


async def _with_mavsdk(port: int, component: str, body: MavsdkBody) -> dict:
    """A MAVSDK instance (its C++ core runs in this process: libcmavsdk, no mavsdk_server)
    on the run's port, the autopilot discovered, ``body`` awaited; destroyed however it ends."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    cfg = Configuration.create_with_component_type(getattr(ComponentType, component))
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK discovered no autopilot"
        return await body(m, system)


MavsdkRun = Callable[[list[str], int, str, MavsdkBody, float], tuple[dict, str]]


@pytest.fixture
def mavsdk_run() -> Iterator[MavsdkRun]:
    """``run(bench_args, port, component, body, timeout)``: `hilbench run` (the plant, and the
    controller unless --external) in its own process and MAVSDK as ``component`` (a
    ComponentType name) talking to it; returns ``body``'s dict and the run's output. Both end
    however the test ends: MAVSDK when ``body`` returns, raises or times out, the run at
    teardown if it still goes (a failed test leaves no process behind)."""
    pytest.importorskip("mavsdk", reason="MAVSDK-Python (the test extras) not installed")
    benches: list[Bench] = []

    def run(bench_args: list[str], port: int, component: str, body: MavsdkBody,
            timeout: float) -> tuple[dict, str]:
        bench = Bench(*bench_args)
        benches.append(bench)
        seen = asyncio.run(asyncio.wait_for(_with_mavsdk(port, component, body), timeout))
        return seen, bench.finish()

    yield run
    for bench in benches:
        bench.stop()
