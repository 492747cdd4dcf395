"""``herdsim perf compare``: two workers (a git worktree of the base revision and this checkout) take turns on
every case and a row per case comes out; no worktree or worker process is left behind; bad cases and
revisions are refused before anything starts."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from herdsim.scripts.perf_compare import parse_case

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(),
                                reason="needs a git checkout")


def _worktrees() -> list[str]:
    out = subprocess.run(["git", "-C", str(ROOT), "worktree", "list", "--porcelain"], capture_output=True, text=True)
    return [line for line in out.stdout.splitlines() if line.startswith("worktree ")]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "herdsim.scripts.perf_compare", *args], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)


def test_compare_against_head_gives_one_row_per_case_and_cleans_up():
    before = _worktrees()
    cases = ["vec:pointmass:2:3", "gym:pointmass:3", "scheme:settled:20", "metrics:30"]
    done = _run("--base", "HEAD", "--cases", *cases, "--rounds", "4", "--slice", "0.05")
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines()
            if line.startswith(("| vec:", "| gym:", "| scheme:", "| metrics:"))]
    assert [row.split("|")[1].strip() for row in rows] == cases
    for row in rows:
        base, new, ratio = (float(re.sub(r"[,\s]", "", x)) for x in row.split("|")[2:5])
        assert base > 0 and new > 0 and ratio > 0
    assert _worktrees() == before, "the base revision's worktree was left behind"
    assert not subprocess.run(["pgrep", "-f", "perf_compare.py --worker"], capture_output=True).stdout, \
        "a worker process outlived the run"


@pytest.mark.parametrize("case", ["vec:pointmass:0:5", "vec:pointmass:2", "gym:mujocco:5", "parallel:pointmass:x",
                                  "mission:5", "fly:50", "train:pointmass:5", "scheme:crowded:20", "scheme:settled",
                                  "scheme:pointmass:20", "metrics", "metrics:x", "metrics:0", "metrics:pointmass:5"])
def test_malformed_cases_are_refused_naming_the_forms(case):
    with pytest.raises(ValueError, match=r"vec:BACKEND:WORLDS:N|at least 1"):
        parse_case(case)


def test_an_unknown_revision_is_refused_before_any_worker_starts():
    before = _worktrees()
    done = _run("--base", "no-such-revision", "--cases", "mission")
    assert done.returncode == 2
    assert "cannot check out --base 'no-such-revision'" in done.stderr
    assert _worktrees() == before


def test_perf_pointmass_writes_its_table_and_json(tmp_path, capsys):
    """``herdsim perf pointmass --json``: one row per layout and size, with the per-robot ratio to n = 200
    (rates are printed, never asserted)."""
    import json

    from herdsim.scripts import perf_pointmass

    out = tmp_path / "pointmass.json"
    perf_pointmass.main(["--sizes", "20", "200", "--seconds", "0.2", "--json", str(out)])
    rows = json.loads(out.read_text())["rows"]
    layouts = perf_pointmass.LAYOUTS
    assert [(r["layout"], r["n"]) for r in rows] == [(layout, n) for layout in layouts for n in (20, 200)]
    assert all(r["steps_per_s"] > 0 and r["mean_degree"] > 0 for r in rows)
    assert [r["per_robot_vs_200"] for r in rows if r["n"] == 200] == [1.0] * len(layouts)
    assert "| settled | 200 |" in capsys.readouterr().out
