"""campaigns/table_cli.py, the table scripts' shared command line: the scripts run as files
(their import of the sibling module is what a user's command exercises), one line for a
folder without runs, the table on stdout and the rows as JSON."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]


def _table_cli():  # noqa: ANN202 - the module, loaded from its file as the scripts see it
    spec = importlib.util.spec_from_file_location("table_cli", ROOT / "campaigns" / "table_cli.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize(("script", "says"), [
    ("field_robot_faults.py", "no campaign summary there"),
    ("tricopter_table2.py", "no runs (no */result.json)"),
])
def test_a_folder_without_runs_is_one_line(script: str, says: str, tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, str(ROOT / "campaigns" / script), str(tmp_path)],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 2
    assert p.stdout == ""
    assert p.stderr.count("\n") == 1 and says in p.stderr and str(tmp_path) in p.stderr


def test_table_on_stdout_rows_as_json(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cli = _table_cli()
    (tmp_path / "a-nmpc").mkdir()
    (tmp_path / "a-nmpc" / "result.json").write_text("{}")
    (tmp_path / "b-nmhe").mkdir()
    (tmp_path / "b-nmhe" / "result.json").write_text("{}")
    assert list(cli.case_dirs(tmp_path)) == ["a-nmpc", "b-nmhe"]

    def rows(out: Path) -> dict[str, dict]:
        return {k: {"n": len(k)} for k in cli.case_dirs(out)}

    def table(r: dict[str, dict]) -> str:
        return "\n".join(f"| {k} | {v['n']} |" for k, v in r.items())

    out_json = tmp_path / "rows.json"
    rc = cli.table_main("Doc line.\n\nmore", rows, table, lambda out: None,
                        [str(tmp_path), "--json", str(out_json)], json_indent=1)
    assert rc == 0
    assert capsys.readouterr().out == "| a-nmpc | 6 |\n| b-nmhe | 6 |\n"
    assert json.loads(out_json.read_text()) == {"a-nmpc": {"n": 6}, "b-nmhe": {"n": 6}}
    assert out_json.read_text().startswith('{\n "a-nmpc"')  # the indent asked for

    rc = cli.table_main("Doc.", rows, table, lambda out: None,
                        [str(tmp_path), "--json", str(tmp_path / "no" / "such" / "x.json")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "cannot write" in err
