"""``nav2goal closed-loop``: rows in the lake, a JSON of every episode, same seeds same numbers,
one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipelines.cli import app
from storage import Lake

pytestmark = pytest.mark.slow
runner = CliRunner()


def _run(lake: Path, *extra: str) -> tuple[int, str]:
    r = runner.invoke(
        app,
        ["closed-loop", "--lake", str(lake), "--policy", "direct", "--trials", "2", "--seed", "7",
         "--world", "calm", "--world-seed", "3", "--goal-min", "3", "--goal-max", "5", *extra],
    )  # fmt: skip
    return r.exit_code, r.output


def test_closed_loop_writes_rows_and_json_and_repeats(tmp_path: Path) -> None:
    lake = tmp_path / "lake"
    lake.mkdir()
    code, out = _run(lake, "--json", str(tmp_path / "a.json"))
    assert code == 0, out
    assert "reached" in out and "coral_visible" in out
    df = Lake(lake).read("closed_loop")
    assert df.height == 2 and set(df["policy"]) == {"direct"} and set(df["mission"]) == {"pair"}
    doc = json.loads((tmp_path / "a.json").read_text())
    assert len(doc["episodes"]) == 2 and len(doc["episodes"][0]["trace"]["x"]) > 10
    assert [e["coral_visible"] for e in doc["episodes"]] == df["coral_visible"].to_list()
    code, _ = _run(lake, "--json", str(tmp_path / "b.json"))
    assert code == 0
    again = json.loads((tmp_path / "b.json").read_text())
    assert again["episodes"] == doc["episodes"] and again["aggregate"] == doc["aggregate"]
    assert Lake(lake).read("closed_loop").height == 2  # the same eval_id is replaced
    code, _ = _run(lake, "--seed", "8")
    assert code == 0 and Lake(lake).read("closed_loop").height == 4


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policy", "gc"], "needs --run"),
        (["--policy", "nope"], "direct, bc or gc"),
        (["--policy", "gc", "--run", "/nonexistent/run"], "does not exist"),
        (["--policy", "direct", "--env", "moon"], "field 'env'"),
        (["--policy", "direct", "--behaviour", "/some/bc"], "not 'direct''s"),
        (["--policy", "direct", "--behaviour-heads", "roll"], "behaviour_heads"),
        (["--policy", "direct", "--behaviour-weight", "-1"], "behaviour_weight"),
    ],
)
def test_user_errors_exit_non_zero_with_one_line(
    tmp_path: Path, args: list[str], message: str
) -> None:
    r = runner.invoke(app, ["closed-loop", "--lake", str(tmp_path), "--trials", "1", *args])
    assert r.exit_code == 1
    assert message in r.output and "Traceback" not in r.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--explore"], "needs --policy RUN_DIR"),
        (["--policy", "/nonexistent/run", "--explore"], "neither 'expert' nor a run directory"),
        (["--fence", "12"], "--fence needs --policy RUN_DIR"),
        (["--shield"], "--shield needs --policy RUN_DIR"),
        (["--ceiling", "4"], "--ceiling needs --policy RUN_DIR"),
    ],
)
def test_simulate_logs_policy_errors(tmp_path: Path, args: list[str], message: str) -> None:
    r = runner.invoke(app, ["simulate-logs", "--out", str(tmp_path), "--minutes", "0.01", *args])
    assert r.exit_code == 2
    assert message in " ".join(r.output.split()) and "Traceback" not in r.output
