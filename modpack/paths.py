"""Where modpack's folders are: the ones it ships, and the user's state.

Shipped: `conf/` (the Hydra tree), `leader_arms/` and `recipes/` sit at the repository root. A wheel
carries them as `modpack/_data/...` (see pyproject's force-include). Everything that needs one
of them asks this module, so nothing depends on the working directory.

The user's state follows the XDG base directories, one `modpack` folder in each:

    $XDG_CONFIG_HOME/modpack/ (~/.config/modpack)       calibrations and pairings
        calibration/<leader_arm>.yaml                   `modpack calibrate arms`
        calibration/webxr_calibration.yaml              `modpack calibrate webxr`
        webxr/                                          the phone page's certificate, key, paired phone
        emulated/calibration/, emulated/webxr/          the same for emulated and scripted devices
    $XDG_DATA_HOME/modpack/   (~/.local/share/modpack)  datasets, training runs
    $XDG_CACHE_HOME/modpack/  (~/.cache/modpack)        decoded training frames

What an emulator or a scripted operator calibrates or pairs goes under `emulated/`, so a run
with the real devices never reads it and an emulated run never overwrites the real files.
A config field that names a path explicitly is used as given instead (`state_dir`'s callers
resolve null to the standard place). Files from before this layout are moved on first use
(`adopt_legacy`), with one line saying where to.
"""

from __future__ import annotations

import errno
import os
import shutil
import sys
from importlib import resources
from pathlib import Path
from typing import Callable, Optional

_PACKAGE_DIR = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    repo_copy = _PACKAGE_DIR.parent / name
    if repo_copy.is_dir():
        return repo_copy
    installed_copy = _PACKAGE_DIR / "_data" / name
    if installed_copy.is_dir():
        return installed_copy
    raise FileNotFoundError(f"modpack's '{name}' folder is missing from this install ({repo_copy} or {installed_copy})")


def conf_dir() -> Path:
    """The Hydra config tree."""
    return _data_dir("conf")


def leader_arms_dir() -> Path:
    """Generated leader arms, one folder each."""
    return _data_dir("leader_arms")


def recipes_dir() -> Path:
    """The shipped recipes (`modpack run <name>`)."""
    return _data_dir("recipes")


def resolve_asset(ref: str) -> Path:
    """Turn a config asset reference into a path.

    `package://<python package>/<path>` is a file shipped inside an installed package
    (e.g. `package://arx5_interface/models/X5.urdf`), `modpack://<path>` one inside modpack,
    `leader_arms://<name>/<file>` one in the leader-arm folder; anything else is a plain path.
    """
    if ref.startswith("package://"):
        package, _, rest = ref[len("package://"):].partition("/")
        try:
            root = resources.files(package)
        except ModuleNotFoundError as err:
            raise FileNotFoundError(f"asset {ref!r}: Python package {package!r} is not installed") from err
        path = Path(str(root / rest))
    elif ref.startswith("modpack://"):
        path = _PACKAGE_DIR / ref[len("modpack://"):]
    elif ref.startswith("leader_arms://"):
        path = leader_arms_dir() / ref[len("leader_arms://"):]
    else:
        path = Path(ref).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"asset {ref!r} not found at {path}")
    return path


# --------------------------------------------------------------------------- user state
APP = "modpack"
EMULATED = "emulated"  # subfolder of the config home for emulated and scripted devices
STATE_KINDS = ("calibration", "webxr")  # the folders state_dir knows
LEGACY_HOME = "~/.modpack"  # where calibrations went before the XDG layout


def _xdg_home(var: str, default: str) -> Path:
    """An XDG base directory: the variable when it holds an absolute path (the spec says to
    ignore a relative one), else its default under the home folder."""
    value = os.environ.get(var, "")
    return Path(value) if value and os.path.isabs(value) else Path.home() / default


def config_home() -> Path:
    """$XDG_CONFIG_HOME/modpack (~/.config/modpack): calibrations and pairings."""
    return _xdg_home("XDG_CONFIG_HOME", ".config") / APP


def data_home() -> Path:
    """$XDG_DATA_HOME/modpack (~/.local/share/modpack): datasets, training runs."""
    return _xdg_home("XDG_DATA_HOME", ".local/share") / APP


def cache_home() -> Path:
    """$XDG_CACHE_HOME/modpack (~/.cache/modpack): what can be rebuilt (decoded frames)."""
    return _xdg_home("XDG_CACHE_HOME", ".cache") / APP


def state_dir(kind: str, emulated: bool = False) -> Path:
    """The standard folder of one kind of device state: `calibration` (one file per
    calibrated device) or `webxr` (the phone page's certificate and paired phone), under
    config_home(); under config_home()/emulated when the device is emulated or scripted."""
    if kind not in STATE_KINDS:
        raise ValueError(f"unknown kind of state {kind!r} (known: {', '.join(STATE_KINDS)})")
    return config_home() / (EMULATED if emulated else "") / kind


def configured_dir(value: Optional[str], kind: str, emulated: bool = False) -> Path:
    """A config field naming a state folder: the path the user set, as given (~ expanded), or,
    for null (or empty), the standard place state_dir(kind, emulated)."""
    if value is None or str(value) == "":
        return state_dir(kind, emulated)
    return Path(str(value)).expanduser()


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def adopt_legacy(target: Path, legacy: Path, why: str = "", say: Callable[[str], None] = _say) -> Path:
    """Where to read `target` from when a file may still be at its old place `legacy`.

    With `target` missing and `legacy` present, the file is moved to `target` (atomically on
    one filesystem; copied, then removed, across two) and `say` gets one line saying so; the
    old folder is removed when that leaves it empty. Where the move fails (permissions), the
    old file is read where it is, and the line says that. Returns the path to read.
    """
    target, legacy = Path(target), Path(legacy)
    if target.exists() or not legacy.is_file():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.rename(legacy, target)
        except OSError as err:
            if err.errno != errno.EXDEV:
                raise
            tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
            shutil.copy2(legacy, tmp)
            os.replace(tmp, target)
            legacy.unlink()
    except OSError as err:
        if target.exists():  # another process of the same run moved it first
            return target
        if not legacy.is_file():
            return target
        say(f"modpack: reading {legacy} from its old place: cannot move it to {target} "
            f"({err.strerror or err}); move it there yourself")
        return legacy
    say(f"modpack: moved {legacy} to {target}{why}")
    old_home = Path(LEGACY_HOME).expanduser()
    for folder in (legacy.parent, legacy.parent.parent):
        if folder != old_home and old_home not in folder.parents:
            break  # only ~/.modpack and what is inside it: never ~/.config
        try:
            folder.rmdir()  # only when empty
        except OSError:
            break
    return target


def calibration_file(name: str, emulated: bool, legacy: str,
                     emulator_wrote: Callable[[Path], Optional[str]]) -> Path:
    """A calibration file's standard place, state_dir("calibration", emulated)/name, with the
    file from before the XDG layout (`legacy`) moved on first use: to the emulated place
    (whichever run asks) when `emulator_wrote(legacy)` gives a reason (the line's end, saying why),
    else to the real place by the first run with the real device; an emulated run leaves a real
    device's file where it is, so the emulator's values are never taken for the real ones."""
    target = state_dir("calibration", emulated) / name
    old = Path(legacy).expanduser()
    if target.exists() or not old.is_file():
        return target
    reason = emulator_wrote(old)
    if reason is not None:
        adopt_legacy(state_dir("calibration", True) / name, old, reason)
        return target
    if emulated:
        return target  # a real device's calibration: the next run with the real device moves it
    return adopt_legacy(target, old)

