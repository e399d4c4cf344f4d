"""Compose the Hydra config tree into one validated, typed config.

Every failure (unknown option, unknown key, wrong type, missing value, out-of-range value)
becomes a `ConfigError` with one line that says what is wrong and where; the CLI prints it
and exits 2.
"""

from __future__ import annotations

import re
from typing import Iterable, Optional, Sequence

from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import HydraException, MissingConfigException, OverrideParseException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from modpack.config.schema import ModpackConfig
from modpack.config.store import module_schemas, register_schemas
from modpack.config.validate import validate
from modpack.paths import conf_dir


class ConfigError(Exception):
    """A config that cannot be used; str() is the one line shown to the user."""


def compose(overrides: Sequence[str] = (), config_name: str = "config") -> DictConfig:
    """Compose `conf/<config_name>.yaml` with Hydra overrides, then validate it."""
    register_schemas()
    overrides = _drop_null_groups(list(overrides))
    if not _names_group(overrides, "leader_arm"):
        # Which leader arm does the robot default to? Read from the robot's YAML where the
        # overrides are plain, else from a first composition pass (leader_arm.* overrides
        # cannot apply before one is selected).
        yaml_arm = _default_leader_arm(overrides, config_name)
        if yaml_arm:
            overrides.append(f"leader_arm={yaml_arm}")
            cfg = _compose(overrides, config_name)
        else:
            first = [o for o in overrides if not re.match(r"^[+~]{0,2}leader_arm\.", o)]
            robot_cfg = _compose(first, config_name)
            # no robot (`~robot`): no default arm; the checks below say what is missing
            default_arm = None if OmegaConf.is_missing(robot_cfg, "robot") else robot_cfg.robot.default_leader_arm
            if default_arm:
                overrides.append(f"leader_arm={default_arm}")
            cfg = _compose(overrides, config_name) if default_arm or first != overrides else robot_cfg
    else:
        cfg = _compose(overrides, config_name)
    try:
        OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
        # `+key=value` overrides bypass Hydra's struct mode; a strict merge into the schema
        # catches the keys they add that no schema declares.
        OmegaConf.merge(OmegaConf.structured(ModpackConfig), OmegaConf.to_container(cfg))
        schemas = module_schemas()
        for name, node in cfg.modules.items():
            if name in schemas:
                OmegaConf.merge(OmegaConf.structured(schemas[name]), OmegaConf.to_container(node))
    except OmegaConfBaseException as err:
        raise ConfigError(_omegaconf_line(err)) from None
    validate(cfg)
    return cfg


def _default_leader_arm(overrides: list[str], config_name: str) -> Optional[str]:
    """The robot's default_leader_arm read straight from conf/robot/<robot>.yaml, which saves
    composing the whole config twice (a second of Hydra per command). None when anything is
    unusual (no robot, an override of the key or of the robot group's package, a file that
    does not say): then the first composition pass finds it, or says what is wrong."""
    robot = None
    for o in overrides:
        if re.match(r"^([+~]{0,2}robot(@|\.default_leader_arm\b)|[+~]{1,2}robot\b)", o):
            return None
        match = re.match(r"^robot=([A-Za-z0-9_]+)$", o)
        if match:
            robot = match.group(1)
    if robot is None:
        try:
            defaults = OmegaConf.load(conf_dir() / f"{config_name}.yaml").get("defaults", [])
        except (OSError, OmegaConfBaseException):
            return None
        robot = next((d.get("robot") for d in defaults if isinstance(d, DictConfig) and "robot" in d), None)
        if not isinstance(robot, str):
            return None
    path = conf_dir() / "robot" / f"{robot}.yaml"
    try:
        arm = OmegaConf.load(path).get("default_leader_arm") if path.is_file() else None
    except OmegaConfBaseException:
        return None
    return arm if isinstance(arm, str) and re.fullmatch(r"[A-Za-z0-9_]+", arm) else None


def _drop_null_groups(overrides: list[str]) -> list[str]:
    """`leader_arm=null` means the robot's default arm (as in conf/config.yaml), so it is
    dropped; any other `group=null` is a one-line error naming the group's options (Hydra
    itself raises a ValueError with a traceback)."""
    out = []
    for o in overrides:
        match = re.match(r"^([A-Za-z_]\w*)=(null|None|)$", o)
        if match and (conf_dir() / match.group(1)).is_dir():
            group = match.group(1)
            if group == "leader_arm":
                continue
            none = "; modules=[] for none" if group == "modules" else ""
            raise ConfigError(f"config: {o}: the {group} group needs an option "
                              f"(available: {', '.join(group_options(group)) or 'none'}{none})")
        out.append(o)
    return out


def _names_group(overrides: Iterable[str], group: str) -> bool:
    return any(re.match(rf"^[+~]{{0,2}}{group}(@[^=]*)?=", o) for o in overrides)


def _compose(overrides: list[str], config_name: str) -> DictConfig:
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3", job_name="modpack"):
            return hydra_compose(config_name=config_name, overrides=overrides)
    except MissingConfigException as err:
        raise ConfigError(_missing_option_line(err)) from None
    except OverrideParseException as err:
        raise ConfigError(f"config: cannot parse override: {_first_line(err)}") from None
    except OmegaConfBaseException as err:
        raise ConfigError(_omegaconf_line(err)) from None
    except HydraException as err:
        cause = err.__cause__ or err.__context__
        if isinstance(cause, OmegaConfBaseException):
            where = re.match(r"In '([^']+)'", str(err))
            suffix = f" in conf/{where.group(1)}.yaml" if where else ""
            raise ConfigError(_omegaconf_line(cause) + suffix) from None
        if isinstance(cause, AssertionError) or "NoneType" in str(cause):
            raise ConfigError(f"config: {_first_line(err)}: it sets a key inside a group that is not selected "
                              "(e.g. modules.arms.* needs modules=[arms])") from None
        raise ConfigError(f"config: {_first_line(err)}") from None
    except AssertionError:
        raise ConfigError("config: an override sets a key inside a group that is not selected "
                          "(e.g. modules.arms.* needs modules=[arms])") from None
    finally:
        GlobalHydra.instance().clear()


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def group_options(group: str) -> list[str]:
    """The options of a config group: the YAML files in conf/<group>/."""
    return sorted(p.stem for p in (conf_dir() / group).glob("*.yaml"))


def _missing_option_line(err: MissingConfigException) -> str:
    text = str(err)
    match = re.search(r"Could not (?:find|load) '([^']+)'", text)
    if match and "/" in match.group(1):
        group, _, name = match.group(1).rpartition("/")
        have = ", ".join(group_options(group)) or "none"
        return f"config: unknown {group} option '{name}' (available: {have})"
    return f"config: {text.strip().splitlines()[0]}"


def _omegaconf_line(err: OmegaConfBaseException) -> str:
    key = getattr(err, "full_key", None) or ""
    msg = getattr(err, "msg", None) or str(err)
    msg = msg.strip().splitlines()[0]
    kind = type(err).__name__
    if key.startswith("modules.") and "not in struct" in msg:
        module = key.split(".")[1]
        return f"config: module '{module}' is not selected (add modules=[{module}] to set {key})"
    match = re.search(r"Key '([^']+)' not in '([^']+)'", msg)
    if match:
        return f"config: unknown key '{key or match.group(1)}' ({match.group(2)} has no field '{match.group(1)}')"
    if kind == "MissingMandatoryValue":
        return f"config: missing value for '{key}' (set it on the command line, e.g. {key}=...)"
    if kind in ("ValidationError", "ConfigTypeError"):
        return f"config: wrong type at '{key}': {msg}"
    return f"config: {'at ' + repr(key) + ': ' if key else ''}{msg}"
