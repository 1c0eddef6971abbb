"""Ray: the sharded benchmark, generator and labeller give the serial results, survive a killed worker, resume."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytest.importorskip("mujoco")

from canonnav.cluster import CRASH_ONCE_ENV, ray_session  # noqa: E402
from canonnav.sim.cli import main  # noqa: E402
from canonnav.training.labels_cli import main as labels_main  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]  # one worker: one local Ray instance


@pytest.fixture(scope="module", autouse=True)
def drill(tmp_path_factory):
    """One local Ray instance for the module (each start costs seconds), its workers started with the crash drill
    pointed at a marker file that exists: disarmed. Deleting the marker arms it, and the first task to start then
    kills its worker process (``canonnav.cluster.CRASH_ONCE_ENV``), once."""
    marker = tmp_path_factory.mktemp("drill") / "killed"
    marker.touch()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(CRASH_ONCE_ENV, str(marker))
        with ray_session():  # the commands' --ray finds it running and leaves it so
            yield marker

SMALL = ["eval", "--family", "indoor", "--configs", "quick", "--routes", "1", "--route-length", "12",
         "--threads", "1", "--no-progress"]


def _eval(tmp: Path, name: str, *extra: str) -> dict:
    out = tmp / f"{name}.json"
    assert main([*SMALL, *extra, "--json", str(out)]) == 0
    return json.loads(out.read_text())["families"]["indoor"]


def test_ray_eval_equals_the_serial_run_case_for_case(tmp_path) -> None:
    six = ("--intervals", "6")  # the canonnav planner renders and plans: one interval keeps it to seconds
    serial = _eval(tmp_path, "serial", "--planner", "straight", "canonnav", *six)
    sharded = _eval(tmp_path, "ray", "--planner", "straight", "canonnav", "--ray", *six)
    assert len(serial["results"]) == 8 and {r["planner"] for r in serial["results"]} == {"straight",
                                                                                          "canonnav:default"}
    assert sharded["results"] == serial["results"]  # every subgoal's outcome, in the serial order
    assert sharded["summary"] == serial["summary"]
    assert sharded["ray"]["cases"] == 2 * 1 * 2 and sharded["ray"]["resumed"] == 0  # planners x intervals x cams


def test_ray_eval_survives_a_killed_worker_and_resumes(tmp_path, drill) -> None:
    serial = _eval(tmp_path, "serial", "--planner", "straight", "oracle")
    drill.unlink()  # armed: the first task to start kills its worker process
    resume = tmp_path / "resume"
    killed = _eval(tmp_path, "killed", "--planner", "straight", "oracle", "--ray", "--resume", str(resume))
    assert drill.exists(), "no worker died: the drill did not run"
    assert killed["results"] == serial["results"]
    (saved,) = resume.glob("cases-indoor-*.jsonl")
    lines = saved.read_text().splitlines()
    assert len(lines) == 12
    saved.write_text("\n".join(lines[:5]) + "\n" + lines[5][: len(lines[5]) // 2])  # interrupted mid-write
    resumed = _eval(tmp_path, "resumed", "--planner", "straight", "oracle", "--ray", "--resume", str(resume))
    assert resumed["ray"]["resumed"] == 5 and resumed["results"] == serial["results"]
    other = _eval(tmp_path, "other", "--planner", "straight", "--ray", "--resume", str(resume))
    assert other["ray"]["resumed"] == 0  # other planners: their own file, nothing of the first run's reused
    assert len(list(resume.glob("cases-indoor-*.jsonl"))) == 2


def test_ray_generate_and_labels_write_the_serial_files(tmp_path) -> None:
    args = ["generate", "--worlds", "1", "--cameras-per-world", "2", "--samples-per-camera", "3", "--family",
            "outdoor", "indoor", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "serial")]) == 0
    assert main([*args, "--out", str(tmp_path / "ray"), "--ray"]) == 0
    assert labels_main([str(tmp_path / "serial")]) == 0
    assert labels_main([str(tmp_path / "ray"), "--ray"]) == 0
    files = sorted(p.relative_to(tmp_path / "serial") for p in (tmp_path / "serial").rglob("*.npz"))
    assert len(files) == 8  # 4 shards and their labels
    for rel in files:
        assert (tmp_path / "ray" / rel).read_bytes() == (tmp_path / "serial" / rel).read_bytes(), rel


def test_resume_needs_ray(capsys) -> None:
    assert main([*SMALL, "--planner", "straight", "--resume", "somewhere"]) == 2
    assert "--resume needs --ray" in capsys.readouterr().err
