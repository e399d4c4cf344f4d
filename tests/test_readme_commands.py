"""Every `modpack ...` command the README and the help texts show runs as printed (issue 19: the
README's own real-device commands failed with "Key 'left_arm' is not in struct").

Each command is parsed by the CLI's own parser (so an option that does not exist, a bad value or
a missing argument fails) and, for the stages that compose a config, composed from its overrides
with the stage's own planning (so a key that is not in the schema, or a device the command leaves
unnamed, fails). Nothing starts: the hardware commands need no hardware. Lines shown after a `$`
prompt are the README's examples of refused input: those must be refused with one line.
"""

from __future__ import annotations

import re
import shlex
from itertools import product
from pathlib import Path

import pytest

from modpack.cli.main import app
from modpack.config import ConfigError, compose

README = Path(__file__).resolve().parents[1] / "README.md"

#: stand-ins for the placeholders the texts use
PLACEHOLDERS = {"<robot-ip>": "192.168.1.20", "<stage>": "teleop"}


def _shell_lines(text: str) -> list[tuple[int, str]]:
    """(line number, command) for each line of a ``` block that runs modpack: continuation
    lines joined, comments and redirections dropped."""
    out, in_block, pending, start = [], False, "", 0
    for number, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            in_block, pending = not in_block, ""
            continue
        if not in_block:
            continue
        if not pending:
            start = number
        line = pending + " " + line.strip() if pending else line.strip()
        if line.endswith("\\"):
            pending = line[:-1]
            continue
        pending = ""
        if re.match(r"^(\$ )?modpack ", line):
            out.append((start, line))
    return out


def _help_lines() -> list[tuple[str, str]]:
    """(command path, example) for each `modpack ...` example in a command's help."""
    import typer

    root = typer.main.get_command(app)
    ctx = root.make_context("modpack", ["--help"], resilient_parsing=True)
    out = []

    def walk(cmd, path):
        for line in re.sub(r"\\\n\s*", " ", cmd.help or "").splitlines():  # `\` ends a line that goes on
            line = line.replace("\\[", "[")
            for example in re.findall(r"`(modpack [^`]+)`", line):
                out.append((" ".join(path) or "modpack", example))
            match = re.match(r"^\s*(?:[A-Z][\w ]*:)?\s*(modpack \S.*)$", line)
            if match and "`" not in match.group(1):
                out.append((" ".join(path) or "modpack", match.group(1)))
        if hasattr(cmd, "list_commands"):
            for name in cmd.list_commands(ctx):
                walk(cmd.get_command(ctx, name), [*path, name])

    walk(root, [])
    return out


def _variants(command: str) -> list[list[str]]:
    """The argument lists a documented line stands for: `[--a|--b]` is one run each, `...`
    (more of the same) and `> file` are dropped, placeholders get stand-ins."""
    command = re.sub(r"\s#.*$", "", command).strip()
    for placeholder, value in PLACEHOLDERS.items():
        command = command.replace(placeholder, value)
    left = re.findall(r"<[^>\s]+>", command)
    assert not left, f"no stand-in for the placeholder {left[0]} in: {command}"
    words = shlex.split(command)
    if ">" in words:
        words = words[:words.index(">")]
    words = [w for w in words if w != "..."]
    choices = [w[1:-1].split("|") if re.fullmatch(r"\[--[^\]]+\]", w) else [w] for w in words]
    return [list(c) for c in product(*choices)]


def _command(words: list[str]):
    """(click command, its path, its own arguments) for `modpack <group> <command> args...`."""
    import typer

    cmd = typer.main.get_command(app)
    ctx = cmd.make_context("modpack", ["--help"], resilient_parsing=True)
    path, rest = [], words[1:]
    while hasattr(cmd, "list_commands") and rest and rest[0] in cmd.list_commands(ctx):
        path.append(rest[0])
        cmd = cmd.get_command(ctx, rest.pop(0))
    assert not hasattr(cmd, "list_commands"), f"`modpack {' '.join(path)}` needs a command after it"
    return cmd, path, rest


def _with_base_module(overrides):
    from modpack.cli.calibrate.webxr import _with_base_module as add

    return add(list(overrides))


#: stages that compose a config from their overrides, and what more they do before starting
COMPOSING = {"teleop", "record", "train", "bridge", "config show", "sim snapshot", "calibrate arms",
             "calibrate webxr", "leader emulate", "deploy"}


def check(words: list[str]) -> None:
    """Parse and compose one documented command as its stage would, starting nothing."""
    cmd, path, rest = _command(words)
    if "--help" in rest or "-h" in rest:
        return
    ctx = cmd.make_context(" ".join(path), list(rest))  # an unknown option or bad value raises here
    stage = " ".join(path)
    if stage not in COMPOSING:
        return
    overrides = list(ctx.params.get("overrides") or [])
    if stage == "calibrate webxr":
        overrides = _with_base_module(overrides)
    if stage == "deploy":  # the robot and task come from the checkpoint; the rest must compose and plan
        from modpack.cli.stages.deploy import CHECKPOINT
        from modpack.deploy.plan import plan_deploy

        if ctx.params.get("replay"):  # recorded episodes in place of a checkpoint (none is recorded here)
            assert not any(CHECKPOINT.match(o) for o in overrides), "--replay takes no checkpoint="
            plan_deploy(compose(overrides), "", [("episode_000001", 1)])
            return
        assert any(CHECKPOINT.match(o) for o in overrides), "deploy needs checkpoint="
        plan_deploy(compose([o for o in overrides if not CHECKPOINT.match(o)]), "checkpoint.pt")
        return
    if stage == "train" and ctx.params.get("multirun"):
        from modpack.cli.stages.train import sweep

        for run in sweep(overrides):
            compose(run)
        return
    cfg = compose(overrides)
    if stage.startswith("calibrate "):
        from modpack.runtime import registry

        module = "arms" if stage == "calibrate arms" else "base"
        missing = registry.modules.get(module).missing_devices(cfg)
        assert not missing, missing[0]
    if stage in ("teleop", "record"):
        from modpack.runtime.plan import plan_teleop

        plan_teleop(cfg)  # a device the command leaves unnamed is refused here (MissingDevice)
        if stage == "record":
            assert cfg.task is not None, "record needs task="


@pytest.fixture(autouse=True)
def _bus_certificates(tmp_path, monkeypatch):
    """The README's TLS commands name ca.pem, robot.pem, backpack.pem ... in the folder they run
    in: make them as the README says (`modpack bus certs`, then copy a machine's files)."""
    import shutil

    from typer.testing import CliRunner

    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["bus", "certs", "--out", "bus-certs", "--robot", "robot=192.168.1.20",
                                      "--backpack", "backpack=192.168.1.30"])
    assert result.exit_code == 0, result.output
    for name in ("ca.pem", "robot.pem", "robot.key", "backpack.pem", "backpack.key"):
        shutil.copy(tmp_path / "bus-certs" / name, tmp_path / name)


@pytest.fixture(scope="module", autouse=True)
def _generated_arms(tmp_path_factory):
    """The README generates a leader arm and then uses it: run its `leader generate urdf=...`
    lines for real, into a copy of leader_arms/ that the commands then see."""
    import shutil

    from typer.testing import CliRunner

    from modpack import paths

    arms = tmp_path_factory.mktemp("leader_arms")
    shutil.copytree(paths.leader_arms_dir(), arms, dirs_exist_ok=True)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(paths, "leader_arms_dir", lambda: arms)
        for _, line in README_LINES:
            words = _variants(line)[0]
            if words[1:3] == ["leader", "generate"] and any(w.startswith("urdf=package://") for w in words):
                result = CliRunner().invoke(app, words[1:])
                assert result.exit_code == 0, result.output
        yield arms


README_LINES = _shell_lines(README.read_text())
RUNS = [(n, line) for n, line in README_LINES if not line.startswith("$ ")]
REFUSED = [(n, line[2:]) for n, line in README_LINES if line.startswith("$ ")]
HELP = _help_lines()


def test_the_readme_and_the_help_show_commands():
    assert len(RUNS) > 40 and REFUSED and len(HELP) > 10


@pytest.mark.parametrize("number,line", RUNS, ids=[f"README:{n}" for n, _ in RUNS])
def test_readme_command_runs_as_printed(number, line):
    for words in _variants(line):
        check(words)


@pytest.mark.parametrize("where,line", HELP, ids=[f"{w}:{i}" for i, (w, _) in enumerate(HELP)])
def test_help_example_runs_as_printed(where, line):
    for words in _variants(line):
        check(words)


@pytest.mark.parametrize("number,line", REFUSED, ids=[f"README:{n}" for n, _ in REFUSED])
def test_readme_example_of_bad_input_is_refused_in_one_line(number, line):
    (words,) = _variants(line)
    with pytest.raises(ConfigError) as err:
        check(words)
    assert "\n" not in str(err.value)


def test_a_broken_command_is_caught():
    """The checker itself: the README's old form of a real-device command (issue 19) and an
    unknown option fail it."""
    from modpack.runtime.plan import MissingDevice

    with pytest.raises(MissingDevice):
        check(shlex.split("modpack teleop robot=arx5 modules=[arms]"))
    with pytest.raises(ConfigError):
        check(shlex.split("modpack teleop robot=arx5 leader_arm.portz.left_arm=/dev/ttyUSB0"))
    with pytest.raises(Exception, match="No such option|no such option"):
        check(shlex.split("modpack bench leader --secondz 5"))


def _rendered_help(path: list[str]) -> str:
    from typer.testing import CliRunner

    result = CliRunner().invoke(app, [*path, "--help"], terminal_width=400)  # no wrapping
    assert result.exit_code == 0, result.output
    return " ".join(w for w in result.output.replace("│", " ").split() if w != "\\")  # `\`: a line goes on


@pytest.mark.parametrize("where", sorted({w for w, _ in HELP}))
def test_help_shows_its_examples_whole(where):
    """Issue 19: rich read `modules=[arms,head]` in a help text as markup and printed `modules=`.
    Every example, bracketed lists included, must reach the rendered help as written."""
    path = [] if where == "modpack" else where.split()
    shown = _rendered_help(path)
    for _, example in (h for h in HELP if h[0] == where):
        assert " ".join(example.split()) in shown, f"`modpack {where} --help` does not show `{example}` whole"


def test_the_overrides_help_shows_its_brackets():
    assert "modules=[arms,head]" in _rendered_help(["teleop"])
