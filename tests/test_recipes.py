"""Recipes (`modpack run`, modpack/recipes/): a bad recipe is one line and exit 2; the dry run;
a done step is skipped and --force reruns it; a failed step stops the recipe and a rerun
resumes from it; each kind resumes as it should (record: the episodes left; train:
resume=true; deploy: a rewritten folder); steps that need a person stop the run; a real record
stage killed mid-recipe resumes; the results table and plot; every shipped recipe composes.

Most tests run the runner on a stand-in for the modpack command (FAKE below: it logs its
arguments and writes what the real stage would, in milliseconds), so they test the runner, not
the stages; the killed-record test and the failing-train test run the real stages."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import modpack
from modpack.cli.main import app
from modpack.recipes import command, load, results, runner as runner_module, state
from modpack.recipes.layout import Layout
from modpack.recipes.plan import steps
from modpack.recording import layout as ds_layout
from tests.conftest import wait_for

REPO = Path(__file__).resolve().parents[1]
RECIPES = sorted((REPO / "recipes").glob("*.yaml"))

FAKE = textwrap.dedent('''
    """A stand-in for `modpack <stage> <overrides>`: logs its arguments, writes what the
    stage would. FAKE_FAIL=<stage> makes that stage fail with one error line."""
    import json, os, sys
    from pathlib import Path

    args = sys.argv[1:]
    with open(os.environ["FAKE_LOG"], "a") as f:
        f.write(json.dumps(args) + "\\n")
    stage = args[0]
    kv = dict(a.split("=", 1) for a in args if "=" in a and not a.startswith("-"))
    if stage in os.environ.get("FAKE_FAIL", "").split(","):
        print(f"{stage}: working", file=sys.stderr)
        print(f"error: fake {stage} failed: no dataset here", file=sys.stderr)
        sys.exit(2)
    if stage in os.environ.get("FAKE_FAIL_STDOUT", "").split(","):  # as a supervisor's summary says it
        print("processes (whole run)\\nFAILED arms: left_arm leader: no valid reply from servo 1\\n+-----+")
        print("a warning", file=sys.stderr)
        sys.exit(1)
    if stage == "record":
        from modpack.recording import layout
        ds = Path(kv["record.root"]) / kv.get("task", "cloth")
        layout.open_dataset(ds, ds.name)
        for _ in range(int(kv.get("episodes", os.environ.get("FAKE_ATTENDED", "1")))):
            ep = layout.create_episode(ds, layout.next_episode_name(ds), {"outcome": "success"})
            layout.write_commit(ep, {"episode": ep.name})
    elif stage == "train":
        out = Path(kv["train.out"])
        out.mkdir(parents=True, exist_ok=True)
        (out / "latest.pt").write_text("a checkpoint")
    elif stage == "deploy":
        out = Path(kv["deploy.out"])
        out.mkdir(parents=True, exist_ok=True)
        n = int(kv["episodes"])
        (out / "evaluation.json").write_text(json.dumps({
            "checkpoint": kv["checkpoint"], "task": "cloth", "episodes": [],
            "by_scenario": [{"scenario": {"cloth": "pink"}, "label": "cloth=pink", "success": n // 2, "total": n // 2},
                            {"scenario": {"cloth": "blue"}, "label": "cloth=blue", "success": 0, "total": n - n // 2}],
            "success": n // 2, "total": n}))
''')

SMALL = """
name: small
out: results
overrides: [task=cloth]
variants:
  a:
    - task.cameras=[head]
  b: []
stages:
  - kind: record
    episodes: 2
    overrides: [operator=scripted, duration=2]
  - kind: train
  - kind: deploy
    episodes: 4
"""

cli = CliRunner()


@pytest.fixture
def fake_program(tmp_path, monkeypatch):
    """The runner on the stand-in command: returns a function that lists the commands run so far."""
    script = tmp_path / "fake_modpack.py"
    script.write_text(FAKE)
    log = tmp_path / "commands.jsonl"
    log.touch()
    monkeypatch.setenv("FAKE_LOG", str(log))
    monkeypatch.setattr(command, "program", lambda: [sys.executable, str(script)])
    return lambda: [json.loads(line) for line in log.read_text().splitlines()]


@pytest.fixture
def fake(fake_program, monkeypatch):
    """The stand-in command, and the override check off (composing takes 1-2 s a step; a test
    of its own composes)."""
    monkeypatch.setattr(runner_module, "compose_check", lambda step, overrides: None)
    return fake_program


def _recipe(tmp_path, text=SMALL, name="small.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _run(*args):
    result = cli.invoke(app, ["run", *map(str, args)])
    return result, result.output


def _stages(commands):
    return [c[0] + ("/" + c[1] if c[0] == "calibrate" else "") for c in commands]


# ------------------------------------------------------------------ bad recipes
BAD = [
    ("stagse: []\n", "unknown field 'stagse'", "did you mean 'stages'?"),
    ("stages:\n  - kind: trian\n", "stages[0]: unknown kind 'trian' (known: calibrate, deploy, person, record, train)",
     "did you mean 'train'?"),
    ("stages:\n  - kind: record\n", "stages[0] (record): episodes: missing", None),
    ("stages:\n  - kind: record\n    episodes: ten\n", "episodes: 'ten' is not a whole number", None),
    ("stages:\n  - kind: record\n    episodes: 0\n", "episodes: 0 is outside [1, 100000]", None),
    ("stages:\n  - kind: deploy\n    episods: 3\n", "unknown field 'episods'", "did you mean 'episodes'?"),
    ("stages:\n  - kind: train\n    overrides: task=box\n", "overrides: a list is needed", None),
    ("stages:\n  - kind: train\n    overrides: ['task=[box']\n", "overrides[0]: cannot parse 'task=[box'", None),
    ("stages:\n  - kind: train\n    overrides: [train.out=/tmp/x]\n", "the recipe runner sets train.out", None),
    ("overrides: [record.root=/tmp/x]\nstages:\n  - kind: train\n", "overrides[0]: record.root=/tmp/x: the recipe runner sets record.root", None),
    ("stages:\n  - kind: train\n  - kind: train\n", "the id 'train' is taken by stages[0]", None),
    ("stages:\n  - kind: calibrate\n    device: armz\n", "device: unknown 'armz' (known: arms, webxr)", "did you mean 'arms'?"),
    ("stages:\n  - kind: person\n", "needs_person: missing", None),
    ("stages:\n  - kind: train\n    options: [resume]\n", "options[0]: 'resume' is no option", None),
    ("variants:\n  head cam: []\nstages:\n  - kind: train\n", "variants: 'head cam' is not a usable name", None),
    ("variants:\n  a: [task.cameras=[head]]\nstages:\n  - kind: train\n", "not valid YAML: line 2", "needs quotes"),
    ("stages:\n  - kind: train\nstages: []\n", "not valid YAML", "the key 'stages' is given twice"),
    ("stages: []\n", "stages: a list of at least one stage is needed", None),
    ("- kind: train\n", "a recipe is a mapping with a stages: list", None),
]


@pytest.mark.parametrize("text,expected,hint", BAD, ids=[b[1][:40] for b in BAD])
def test_a_bad_recipe_is_one_line_and_exit_2(tmp_path, text, expected, hint):
    path = _recipe(tmp_path, text, "bad.yaml")
    result, out = _run(path)
    assert result.exit_code == 2, out
    lines = out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(path) in lines[0], out
    assert expected in lines[0], out
    if hint:
        assert hint in lines[0], out
    assert not (tmp_path / "results").exists()


def test_a_missing_recipe_and_a_bad_confirm_are_one_line_in_a_real_process(tmp_path):
    """The same through the installed command (no traceback), and --confirm of a step that
    needs no person, with its did-you-mean."""
    path = _recipe(tmp_path, "stages:\n  - kind: person\n    id: setup\n    needs_person: Power the robot.\n")
    for args, expected in [(["cloth_smi"], "no recipe file cloth_smi (shipped recipes, by name: box_sim, cloth_real, "
                                           "cloth_sim, cloth_sim_quick); did you mean 'cloth_sim'?"),
                           ([str(path), "--confirm", "setpu"], "has no step 'setpu' that needs a person (those that "
                                                              "do: setup); did you mean 'setup'?")]:
        proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "run", *args], capture_output=True,
                              text=True, timeout=60, cwd=tmp_path)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and expected in proc.stderr, proc.stderr


# ------------------------------------------------------------------ dry run, skip, force
def test_dry_run_prints_each_command_and_runs_nothing(tmp_path, fake):
    path = _recipe(tmp_path)
    out_dir = tmp_path / "results"
    result, out = _run(path, "--dry-run")
    assert result.exit_code == 0, out
    assert f"small: 5 steps, results in {out_dir}" in out
    for n, step in enumerate(["record", "train/a", "train/b", "deploy/a", "deploy/b"], 1):
        assert f"[{n}/5] {step}: runs (not run yet)" in out
    assert (f"modpack record task=cloth operator=scripted duration=2 record.root={out_dir / 'data'} episodes=2 "
            "--recover") in out
    assert (f"modpack train task=cloth 'task.cameras=[head]' train.dataset={out_dir / 'data' / 'cloth'} "
            f"train.out={out_dir / 'train' / 'a'}") in out
    assert (f"modpack deploy checkpoint={out_dir / 'train' / 'b' / 'latest.pt'} deploy.out={out_dir / 'eval' / 'b'} "
            f"episodes=4 record.root={out_dir / 'eval' / 'b' / 'rollouts'} task=cloth") in out
    assert fake() == [] and not out_dir.exists()

    assert _run(path)[0].exit_code == 0
    (out_dir / "train" / "a" / "latest.pt").unlink()
    result, out = _run(path, "--dry-run")
    assert "[1/5] record: done, skipped (2 episodes in" in out
    assert f"[2/5] train/a: runs (done before, but no checkpoint at {out_dir / 'train' / 'a' / 'latest.pt'})" in out
    assert "[3/5] train/b: done, skipped" in out
    assert "[4/5] deploy/a: runs (train/a runs again)" in out
    assert "[5/5] deploy/b: done, skipped (success 2/4 (50 %))" in out
    assert "would: rewriting" in out and len(fake()) == 5


def test_a_done_step_is_skipped_and_force_reruns_every_step(tmp_path, fake):
    path = _recipe(tmp_path)
    out_dir = tmp_path / "results"
    result, out = _run(path)
    assert result.exit_code == 0, out
    assert _stages(fake()) == ["record", "train", "train", "deploy", "deploy"]
    assert "[5/5] deploy/b" in out and (out_dir / "results.md").is_file() and (out_dir / "success.png").stat().st_size
    for step in ["record", "train/a", "deploy/b"]:
        st = state.read(Layout(out_dir), step)
        assert st.status == "done" and st.exit_code == 0 and st.command.startswith(f"modpack {step.split('/')[0]} ")

    result, out = _run(path)
    assert result.exit_code == 0 and len(fake()) == 5, out
    assert "[1/5] record: done, skipped (2 episodes in" in out and "[4/5] deploy/a: done, skipped" in out

    (out_dir / "train" / "a" / "notes.txt").write_text("mine")
    result, out = _run(path, "--force")
    assert result.exit_code == 0, out
    assert _stages(fake()[5:]) == ["record", "train", "train", "deploy", "deploy"]
    aside = [p for p in (out_dir / "data").iterdir() if p.name.startswith("cloth.before-")]
    assert len(aside) == 1 and len(ds_layout.episode_names(aside[0])) == 2  # the old dataset, kept
    assert len(ds_layout.episode_names(out_dir / "data" / "cloth")) == 2  # a fresh one, not 4 episodes
    assert f"afresh: the dataset {out_dir / 'data' / 'cloth'} (2 episodes) is kept as {aside[0]}" in out
    assert f"afresh: removing its run folder {out_dir / 'train' / 'a'} (its checkpoint)" in out
    assert not (out_dir / "train" / "a" / "notes.txt").exists()
    assert "resume=true" not in " ".join(fake()[6])


def test_a_changed_step_runs_again_and_rerun_picks_steps(tmp_path, fake):
    path = _recipe(tmp_path)
    assert _run(path)[0].exit_code == 0
    _recipe(tmp_path, SMALL.replace("episodes: 4", "episodes: 6"))
    result, out = _run(path)
    assert result.exit_code == 0, out
    assert "runs again: the recipe changed it since it ran" in out
    assert _stages(fake()[5:]) == ["deploy", "deploy"] and "episodes=6" in fake()[5]

    result, out = _run(path, "--rerun", "train/a")  # afresh, and what reads from it
    assert result.exit_code == 0, out
    assert _stages(fake()[7:]) == ["train", "deploy"] and "train.out=" + str(tmp_path / "results/train/a") in fake()[7]
    assert "resume=true" not in fake()[7] and "runs afresh (--force or --rerun)" in out and "runs again: train/a ran again" in out
    result, out = _run(path, "--rerun", "trian")
    assert result.exit_code == 2 and "--rerun trian: small has no step 'trian'" in out and "did you mean 'train'?" in out


def test_variant_runs_only_the_named_variant_and_a_later_run_goes_on_with_the_others(tmp_path, fake):
    path = _recipe(tmp_path)
    result, out = _run(path, "--variant", "b")
    assert result.exit_code == 0, out
    assert _stages(fake()) == ["record", "train", "deploy"]
    assert all("task.cameras=[head]" not in c for c in fake())  # variant a's override ran nowhere
    assert "[3/3] deploy/b" in out and "cloth=pink" in (tmp_path / "results" / "results.md").read_text()
    result, out = _run(path)  # the rest: record and b are done
    assert result.exit_code == 0, out
    assert _stages(fake()[3:]) == ["train", "deploy"] and "task.cameras=[head]" in fake()[3]
    assert "[4/5] deploy/a" in out and "[5/5] deploy/b: done, skipped" in out
    result, out = _run(path, "--variant", "c")
    assert result.exit_code == 2 and "--variant c: small has no variant 'c' (its variants: a, b)" in out


# ------------------------------------------------------------------ failing and resuming
def test_a_failed_step_stops_the_recipe_and_a_rerun_resumes_from_it(tmp_path, fake, monkeypatch):
    path = _recipe(tmp_path)
    out_dir = tmp_path / "results"
    monkeypatch.setenv("FAKE_FAIL", "train")
    result, out = _run(path)
    assert result.exit_code == 1, out
    assert _stages(fake()) == ["record", "train"]  # nothing after the failed step
    assert ("error: train/a (step 2/5) failed with exit code 2: fake train failed: no dataset here" in out)
    assert f"command: modpack train task=cloth 'task.cameras=[head]' train.dataset={out_dir / 'data' / 'cloth'}" in out
    assert "train: working" in out  # its stderr came through
    st = state.read(Layout(out_dir), "train/a")
    assert st.status == "failed" and st.exit_code == 2 and st.error == "fake train failed: no dataset here"
    assert "error: fake train failed" in (out_dir / ".stages" / "train__a.log").read_text()

    monkeypatch.delenv("FAKE_FAIL")
    monkeypatch.setenv("FAKE_FAIL_STDOUT", "deploy")  # a failure the stage prints on stdout
    result, out = _run(path)
    assert result.exit_code == 1, out
    assert "runs again: failed last time: fake train failed: no dataset here" in out
    assert _stages(fake()[2:]) == ["train", "train", "deploy"]  # record was not run again
    assert ("error: deploy/a (step 4/5) failed with exit code 1: FAILED arms: left_arm leader: no valid reply "
            "from servo 1") in out
    assert "FAILED arms" in (out_dir / ".stages" / "deploy__a.log").read_text()

    monkeypatch.delenv("FAKE_FAIL_STDOUT")
    result, out = _run(path)
    assert result.exit_code == 0, out
    assert _stages(fake()[5:]) == ["deploy", "deploy"]


@pytest.mark.slow  # 15-19 s: torch loads before train reads the dataset
def test_a_real_stage_that_fails_stops_with_its_error_line(tmp_path):
    """The real `modpack train` on a dataset that is not there: its one error line is the
    recipe's reason."""
    path = _recipe(tmp_path, """
        out: results
        stages:
          - kind: train
            overrides: [task=cloth]
    """)
    out_dir = tmp_path / "results"
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "run", str(path)], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert (f"error: train/default (step 1/1) failed with exit code 2: no dataset at {out_dir / 'data' / 'cloth'}"
            in proc.stderr), proc.stderr
    assert state.read(Layout(out_dir), "train/default").status == "failed"


def test_record_resumes_with_the_episodes_left_and_recover(tmp_path, fake):
    """One complete episode, one a crash cut and recovered, one still uncommitted, and a state
    that says running (the runner was killed): the rerun records the two left, with --recover."""
    path = _recipe(tmp_path, SMALL.replace("episodes: 2", "episodes: 3"))
    out_dir = tmp_path / "results"
    ds = out_dir / "data" / "cloth"
    ds_layout.open_dataset(ds, "cloth")
    for attrs, commit in [({"outcome": "success"}, {}), ({"outcome": None}, {"recovered": True}), ({}, None)]:
        ep = ds_layout.create_episode(ds, ds_layout.next_episode_name(ds), attrs)
        if commit is not None:
            ds_layout.write_commit(ep, {"episode": ep.name, **commit})
    rec = steps(load(path))[0]
    state.write(Layout(out_dir), state.State("record", "running", spec=rec.spec(), started=state.now()))
    result, out = _run(path)
    assert result.exit_code == 0, out
    first = fake()[0]
    assert first[0] == "record" and "episodes=2" in first and first[-1] == "--recover", first
    assert "runs again: cut short last time" in out
    assert "episode_000003 not committed (cut by a crash): --recover keeps what was flushed" in out
    assert "1 of 3 episodes are there: recording the 2 left" in out


def test_train_resumes_a_cut_run_and_starts_afresh_after_a_new_recording(tmp_path, fake):
    path = _recipe(tmp_path)
    out_dir = tmp_path / "results"
    assert _run(path)[0].exit_code == 0
    lay = Layout(out_dir)
    train_a = next(s for s in steps(load(path)) if s.id == "train/a")
    state.write(lay, state.State("train/a", "running", spec=train_a.spec(), started=state.now()))
    result, out = _run(path)
    assert result.exit_code == 0, out
    assert fake()[5][0] == "train" and fake()[5][-1] == "resume=true"
    assert "resume=true continues it" in out
    assert _stages(fake()[6:]) == ["deploy"]  # deploy/a: its checkpoint is newer; deploy/b untouched

    ds_layout.remove_episode(out_dir / "data" / "cloth" / "episode_000002")  # the dataset is short of one
    result, out = _run(path)
    assert result.exit_code == 0, out
    assert _stages(fake()[7:]) == ["record", "train", "train", "deploy", "deploy"]
    assert "episodes=1" in fake()[7]
    assert "the dataset was recorded again since it trained: removing its run folder" in out
    assert "resume=true" not in fake()[8]


# ------------------------------------------------------------------ people
PERSON = """
out: results
overrides: [task=cloth]
stages:
  - kind: person
    id: setup
    needs_person: Power the robot and check its stop button.
  - kind: calibrate
    device: arms
    overrides: [operator=hardware, leader_arm.ports.left_arm=/dev/ttyUSB0, leader_arm.ports.right_arm=/dev/ttyUSB1]
    needs_person: Hold each leader arm in the pose shown and press Enter.
  - kind: record
    attended: true
    episodes: 3
"""


def test_steps_that_need_a_person_stop_the_run_until_confirmed(tmp_path, fake, monkeypatch):
    path = _recipe(tmp_path, PERSON, "real.yaml")
    result, out = _run(path)
    assert result.exit_code == 3 and fake() == [], out
    assert "needs a person: Power the robot and check its stop button." in out
    assert f"then go on with: modpack run {path} --confirm setup" in out

    result, out = _run(path, "--confirm", "setup")
    assert result.exit_code == 3 and fake() == [], out
    assert "needs a person: Hold each leader arm in the pose shown and press Enter." in out
    assert f"--confirm calibrate" in out

    monkeypatch.setenv("FAKE_ATTENDED", "2")  # the person records 2 of the 3 episodes, then quits
    result, out = _run(path, "--confirm", "calibrate")
    assert result.exit_code == 3, out
    assert _stages(fake()) == ["calibrate/arms"] and "[1/3] setup: done, skipped" in out
    assert "needs a person: Record 3 demonstrations of the cloth task (in the live view: s starts an episode" in out

    result, out = _run(path, "--confirm", "record")
    assert result.exit_code == 3, out
    assert _stages(fake()) == ["calibrate/arms", "record"] and "episodes=" not in " ".join(fake()[1])
    assert "not done yet: record (step 3/3): 2 of 3 episodes in" in out and "--confirm record" in out

    monkeypatch.setenv("FAKE_ATTENDED", "1")
    result, out = _run(path, "--confirm", "record")
    assert result.exit_code == 0, out
    assert "2 of 3 episodes are there: recording the 1 left" in out


# ------------------------------------------------------------------ checks before anything runs
def test_the_overrides_of_every_step_are_composed_before_anything_runs(tmp_path, fake_program):
    fake = fake_program
    path = _recipe(tmp_path, """
        out: results
        overrides: [task=cloth]
        variants:
          a: []
          b:
            - task.camras=[head]
        stages:
          - kind: train
          - kind: deploy
    """)
    result, out = _run(path)
    assert result.exit_code == 2, out
    assert out.strip().count("\n") == 0 and "stages[0] (train) variant b: config: unknown key 'task.camras'" in out, out
    assert "did you mean 'cameras'?" in out and fake() == []


def test_a_second_run_of_one_results_folder_is_refused(tmp_path, fake):
    path = _recipe(tmp_path)
    with state.locked(Layout(tmp_path / "results")):
        result, out = _run(path)
    assert result.exit_code == 2 and f"another modpack run (pid {os.getpid()}) is using" in out, out
    assert fake() == []


def test_the_stage_command_imports_this_modpack_from_any_folder(tmp_path):
    """`python -m` would put the current folder first on the path (another checkout's modpack
    there would be imported): the child runs with -P and this package's folder on PYTHONPATH."""
    (tmp_path / "modpack").mkdir()
    (tmp_path / "modpack" / "__init__.py").write_text("raise SystemExit('the wrong modpack')\n")
    python = command.program()[:2]
    proc = subprocess.run([*python, "-c", "import modpack; print(modpack.__file__)"], env=command.environment(),
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == modpack.__file__, proc.stdout + proc.stderr


# ------------------------------------------------------------------ a real stage killed mid-recipe
KILLED = """
out: results
overrides: [robot=arx5, task=cloth]
stages:
  - kind: record
    episodes: 3
    overrides: [operator=scripted, duration=2, dashboard=false]
"""


@pytest.mark.slow
def test_a_stage_killed_mid_recipe_resumes(tmp_path):
    """A real `modpack record` (kinematic follower, scripted operator) under `modpack run`:
    SIGKILL the runner's whole process group once the first episode is committed and the
    second has begun, then run the recipe again: it records only the two episodes left, keeps
    the one the kill cut (recovered, set aside: it does not count) and ends with 3 complete
    episodes, the first one untouched."""
    path = _recipe(tmp_path, KILLED)
    out_dir = tmp_path / "results"
    dataset = out_dir / "data" / "cloth"
    first = dataset / "episode_000001" / ds_layout.COMMIT_FILE
    second = dataset / "episode_000002" / "zarr.json"
    args = [sys.executable, "-m", "modpack.cli.main", "run", str(path)]
    t0 = time.monotonic()
    err = tmp_path / "first-run.err"
    with open(err, "w") as err_file:
        proc = subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=err_file, start_new_session=True)
    try:
        assert wait_for(lambda: first.exists() or proc.poll() is not None, timeout=180, interval=0.05), "no episode"
        assert wait_for(lambda: second.exists() or proc.poll() is not None, timeout=60, interval=0.05)
        assert proc.poll() is None, err.read_text()
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    killed_at = time.monotonic() - t0

    def group_gone() -> bool:
        try:
            os.killpg(proc.pid, 0)
            return False
        except ProcessLookupError:
            return True

    assert wait_for(group_gone, timeout=30), "a process of the killed run lives on"
    assert state.read(Layout(out_dir), "record").status == "running"  # cut: the runner never wrote its end
    before = ds_layout.read_commit(dataset / "episode_000001")
    from modpack.recipes.kinds import Episodes

    cut = Episodes.of(dataset)
    assert cut.complete == ["episode_000001"] and cut.uncommitted == ["episode_000002"], cut
    left = 2

    again = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert "runs again: cut short last time" in again.stdout
    assert f"recording the {left} left" in again.stdout
    st = state.read(Layout(out_dir), "record")
    assert st.status == "done" and f"episodes={left}" in st.command and st.command.endswith("--recover")
    after = Episodes.of(dataset)
    assert len(after.complete) == 3 and not after.uncommitted, after
    assert after.set_aside == ["episode_000002"] and ds_layout.read_commit(dataset / "episode_000002")["recovered"]
    assert after.complete == ["episode_000001", "episode_000003", "episode_000004"]
    assert ds_layout.read_commit(dataset / "episode_000001") == before
    print(f"killed {killed_at:.1f} s after the start; the rerun took {time.monotonic() - t0 - killed_at:.1f} s")


# ------------------------------------------------------------------ results
def _evaluation(path: Path, rows: list[tuple[dict, int, int]]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({
        "checkpoint": str(path.parent / "latest.pt"), "task": "cloth",
        "episodes": [{"episode": f"episode_{k:06d}", "seed": k, "scenario": rows[0][0], "success": True} for k in range(2)],
        "by_scenario": [{"scenario": s, "label": results.label(s), "success": ok, "total": n} for s, ok, n in rows],
        "success": sum(r[1] for r in rows), "total": sum(r[2] for r in rows)}))
    return path


def test_results_table_and_plot_from_evaluation_files(tmp_path):
    pink_left, blue_right = {"cloth": "pink", "basket": "left"}, {"cloth": "blue", "basket": "right"}
    files = {"head_cam": _evaluation(tmp_path / "eval" / "head_cam" / "evaluation.json",
                                     [(pink_left, 7, 8), (blue_right, 6, 7)]),
             "wrist_cam": _evaluation(tmp_path / "eval" / "wrist_cam" / "evaluation.json", [(blue_right, 1, 7)]),
             "all_cam": tmp_path / "eval" / "all_cam" / "evaluation.json"}  # not evaluated yet: left out
    summary = results.write(files, "cloth_sim", tmp_path / "results.md", tmp_path / "success.png")
    text = (tmp_path / "results.md").read_text()
    assert text.startswith("# cloth_sim: success by scenario\n")
    assert "| scenario | head_cam | wrist_cam |\n|---|---|---|\n" in text
    assert "| cloth=pink, basket=left | 7/8 (88 %) | - |" in text
    assert "| cloth=blue, basket=right | 6/7 (86 %) | 1/7 (14 %) |" in text
    assert "| **all** | 13/15 (87 %) | 1/7 (14 %) |" in text
    assert "![success by scenario](success.png)" in text and summary.variants == ["head_cam", "wrist_cam"]
    png = (tmp_path / "success.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000

    (files["wrist_cam"]).write_text(json.dumps({"checkpoint": "x", "task": "cloth", "by_scenario": [
        {"scenario": blue_right, "success": 9, "total": 7}], "success": 9, "total": 7}))
    with pytest.raises(results.EvaluationError, match=r"wrist_cam/evaluation.json: by_scenario\[0\]: success 9 is not within"):
        results.write(files, "cloth_sim", tmp_path / "results.md", tmp_path / "success.png")
    (files["wrist_cam"]).write_text(json.dumps({"checkpoint": "x", "task": "cloth", "success": 1, "total": 7}))
    with pytest.raises(results.EvaluationError, match="by_scenario: missing"):
        results.read_evaluation(files["wrist_cam"])


# ------------------------------------------------------------------ the shipped recipes
def _shipped_steps():
    return [(recipe.stem, step) for recipe in RECIPES for step in steps(load(recipe))]


SHIPPED = _shipped_steps()

#: the paper's variants, as the composed config of each shipped recipe's train steps has them
VARIANTS = {
    ("cloth_sim", "head_cam"): (["head"], False), ("cloth_sim", "wrist_cam"): (["left_wrist", "right_wrist"], False),
    ("cloth_sim", "all_cam"): (["head", "left_wrist", "right_wrist"], False),
    ("cloth_sim_quick", "head_cam"): (["head"], False),
    ("cloth_real", "head_cam"): (["head"], False), ("cloth_real", "wrist_cam"): (["left_wrist", "right_wrist"], False),
    ("cloth_real", "all_cam"): (["head", "left_wrist", "right_wrist"], False),
    ("box_sim", "all_cam"): (["head_left", "head_right", "left_wrist", "right_wrist"], False),
    ("box_sim", "head_cam"): (["head_left", "head_right"], False),
    ("box_sim", "all_cam_torque"): (["head_left", "head_right", "left_wrist", "right_wrist"], True),
}


def test_the_shipped_recipes_are_there():
    assert [r.stem for r in RECIPES] == ["box_sim", "cloth_real", "cloth_sim", "cloth_sim_quick"]
    assert {(r, s.variant) for r, s in SHIPPED if s.kind.name == "train"} == set(VARIANTS)
    real = [s for r, s in SHIPPED if r == "cloth_real"]
    gated = [s.id for s in real if s.kind.needs_person(s)]
    assert gated[:4] == ["setup", "calibrate_arms", "calibrate_phone", "record"]  # calibration and demonstrations
    assert all(s.kind.needs_person(s) for s in real if s.kind.name == "deploy")


@pytest.mark.parametrize("recipe,step", SHIPPED, ids=[f"{r}:{s.id}" for r, s in SHIPPED])
def test_every_shipped_recipe_step_composes(recipe, step, tmp_path):
    """Every step's overrides compose and pass its stage's checks as `modpack run` checks them,
    and its command line parses as the CLI would and composes as the README-commands test
    checks a documented line (the real-device lines name their ports and headset)."""
    from modpack.config import compose
    from tests.test_readme_commands import check

    lay = Layout(tmp_path / "out")
    overrides = step.kind.check_overrides(step, lay)
    if step.kind.runs_command:
        cfg = compose(overrides)
        step.kind.check_config(step, cfg)
        assert cfg.task.name == step.task
        if step.variant:
            cameras, torque = VARIANTS[(recipe, step.variant)]
            assert list(cfg.task.cameras) == cameras and bool(cfg.task.use_torque) == torque
    words = step.kind.plan(step, lay, "new").words
    if words is not None:
        check(["modpack", *words])
