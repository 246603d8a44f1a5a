"""The README's "From Python" example runs as written (from a directory holding `fixtures/`)."""

from __future__ import annotations

import os
import re

from conftest import ROOT


def test_readme_python_example_runs(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## From Python") :]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    os.symlink(ROOT / "fixtures", tmp_path / "fixtures")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(block, "README.md (From Python)", "exec"), scope)
    assert scope["q"].shape == (4, 9)
    assert scope["report"]["report"]["episodes"] == 10_000
    assert (tmp_path / "model.c").exists() and (tmp_path / "out" / "m.wdrq").exists()
    assert scope["m"].format == "f32"
