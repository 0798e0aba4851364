"""The Python snippets of README.md and py/README.md run as written, so they cannot rot.

Each file's ```python blocks run in order in one namespace (as a reader pastes them into one
session), in a temporary working directory.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
READMES = [ROOT / "README.md", ROOT / "py" / "README.md"]


def python_blocks(path: Path) -> list[str]:
    """The bodies of the fenced ```python blocks of a Markdown file."""
    return re.findall(r"^```python\n(.*?)^```$", path.read_text(encoding="utf-8"), flags=re.S | re.M)


def test_the_extractor_finds_fenced_python_blocks_only(tmp_path: Path) -> None:
    text = "# t\n```python\nx = 1\n```\n```sh\nrm -rf /\n```\n```python\ny = x + 1\n```\n"
    p = tmp_path / "probe.markdown"
    p.write_text(text, encoding="utf-8")
    assert python_blocks(p) == ["x = 1\n", "y = x + 1\n"]


@pytest.mark.parametrize("readme", READMES, ids=lambda p: str(p.relative_to(ROOT)))
def test_readme_snippets_run(readme: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    blocks = python_blocks(readme)
    assert blocks, f"{readme} has no python snippet"
    if any("figures" in b for b in blocks):
        pytest.importorskip("matplotlib")
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "__readme__"}
    for i, code in enumerate(blocks):
        exec(compile(code, f"{readme.name}[python block {i + 1}]", "exec"), namespace)
    out = capsys.readouterr().out
    assert out.strip(), "the snippets print what they show"
    if readme.name == "README.md" and readme.parent == ROOT:
        # The quick start's claims: Example 3 ends home in mode 2, the landing lands and its
        # figure is written, the Monte Carlo has one row per run.
        tr = namespace["tr"]
        assert tr.metrics["landed"] and (tmp_path / "figures" / "landing.png").stat().st_size > 10_000
        assert len(namespace["mc"]["final_position_error_m"]) == 16
        assert "mode 2" in out
    else:
        # The package page's claims: Example 1 recovers, the climb is the closed form.
        assert abs(namespace["phi"][-1]) < 1e-3 < abs(namespace["phi"][0])
        assert abs(namespace["state"][2] + 0.05 * namespace["p"].g / 2) < 1e-6
