"""Register the schemas in Hydra's ConfigStore, under `schema/<group>`."""

from __future__ import annotations

import importlib
import pkgutil

from hydra.core.config_store import ConfigStore

from modpack.config import schema

_SCHEMAS = {
    "schema/modpack": schema.ModpackConfig,
    "schema/robot": schema.RobotConfig,
    "schema/leader_arm": schema.LeaderArmConfig,
    "schema/gains": schema.GainsConfig,
    "schema/task": schema.TaskConfig,
    "schema/record": schema.RecordConfig,
    "schema/policy": schema.PolicyConfig,
    "schema/operator": schema.OperatorConfig,
    "schema/bus": schema.BusConfig,
}


def module_schemas() -> dict[str, type]:
    """Each module's schema, from `modpack/modules/<name>/config.py` (NAME, SCHEMA)."""
    import modpack.modules as modules_pkg

    found = {}
    for info in pkgutil.iter_modules(modules_pkg.__path__):
        if not info.ispkg:
            continue
        try:
            config = importlib.import_module(f"{modules_pkg.__name__}.{info.name}.config")
        except ModuleNotFoundError:
            continue
        found[config.NAME] = config.SCHEMA
    return found

_registered = False


def register_schemas() -> None:
    global _registered
    if _registered:
        return
    store = ConfigStore.instance()
    for path, node in _SCHEMAS.items():
        group, _, name = path.rpartition("/")
        store.store(group=group, name=name, node=node)
    for name, node in module_schemas().items():
        store.store(group="schema/modules", name=name, node=node)
    _registered = True
