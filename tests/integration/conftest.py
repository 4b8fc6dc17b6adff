from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]


@pytest.fixture
def make_scenario(tmp_path):
    """A copy of a shipped scenario with some lines replaced, written into tmp_path."""

    def make(name: str = "hovercraft_case1", **replace: str) -> Path:
        text = (ROOT / "scenarios" / f"{name}.toml").read_text()
        text = text.replace('"../fmus', f'"{ROOT}/fmus')
        for old, new in replace.items():
            assert old in text, old
            text = text.replace(old, new)
        path = tmp_path / f"{name}-{len(list(tmp_path.glob('*.toml')))}.toml"
        path.write_text(text)
        return path

    return make
