"""Which processes a teleop run needs, from the composed config."""

from __future__ import annotations

from modpack.runtime import registry
from modpack.runtime.process import import_target
from modpack.runtime.supervisor import ProcessSpec

BRIDGE_TARGET = "modpack.bridge.bridge:Bridge"
SCRIPTED_OPERATOR_TARGET = "modpack.operators.scripted:ScriptedOperator"
EXPERT_OPERATOR_TARGET = "modpack.operators.expert:ExpertOperator"


def enabled_modules(cfg) -> list[str]:
    return [name for name, value in cfg.modules.items() if value is not None]


def _runs_process(cls) -> bool:
    """A module may only modify another (haptics adds to arms) and run no process of its own."""
    return getattr(cls, "runs_process", True)


class MissingDevice(ValueError):
    """The config does not say how to reach a real device (str: the one line to show)."""


def expert_plan(cfg) -> str | None:
    """The task's expert plan ("package.module:Class") when operator=scripted is that task's
    expert: operator.scripted.expert, a task class that names a plan, a simulated world that
    publishes the task's state (sim/state), and every device module the plan moves enabled.
    None otherwise (the scripted operator sweeps, as without a task)."""
    from modpack.bus import keys

    script, task = cfg.operator.get("scripted"), cfg.get("task")
    if cfg.operator.kind != "scripted" or script is None or not script.get("expert", False):
        return None
    if task is None or task.get("name") not in registry.tasks.names() or cfg.robot.bridge.remote:
        return None
    target = getattr(registry.tasks.get(task.name), "expert", None)
    backend = registry.followers.get(cfg.robot.bridge.backend)
    if not target or keys.SIM_STATE not in getattr(backend, "publishes", {}):
        return None
    if not set(import_target(target).devices) <= set(enabled_modules(cfg)):
        return None
    return target


def bridge_spec() -> ProcessSpec:
    """The robot bridge: it stops last, once every command source is gone (the robot holds)."""
    return ProcessSpec("bridge", BRIDGE_TARGET, stop_wave=1)


def plan_teleop(cfg, episodes: bool = False) -> list[ProcessSpec]:
    """Bridge first (unless it runs on the robot), then modules, then the scripted operator
    (the task's expert where `expert_plan` says so). `episodes`: a recorder runs beside them
    (the expert starts each episode's task when the recorder opens it).

    Raises registry.UnknownName for a module that has a config but no registered class, and
    MissingDevice for the first device an enabled module cannot reach (a serial port or the
    headset's address is not set), before anything starts.
    """
    specs: list[ProcessSpec] = []
    if not cfg.robot.bridge.remote:
        specs.append(bridge_spec())
        backend = registry.followers.get(cfg.robot.bridge.backend)
        specs += [ProcessSpec(name, target) for name, target in backend.companions(cfg)]
    owned: set[str] = set()
    plan = expert_plan(cfg)
    expert_devices = set(import_target(plan).devices) if plan else set()
    for name in enabled_modules(cfg):
        cls = registry.modules.get(name)
        missing = cls.missing_devices(cfg)
        if missing:
            raise MissingDevice(missing[0])
        owned.update(cls.drives(cfg))
        if _runs_process(cls):
            # a device the expert moves follows the expert's targets (bus.follow)
            options = {"expert": True} if name in expert_devices else {}
            specs.append(ProcessSpec(name, f"{cls.__module__}:{cls.__qualname__}", options))
    if plan:
        specs.append(ProcessSpec("operator", EXPERT_OPERATOR_TARGET, {"plan": plan, "episodes": episodes}))
    elif cfg.operator.kind == "scripted":
        streams = list(cfg.robot.groups) + (["base"] if cfg.robot.base is not None else [])
        drive = [s for s in streams if s not in owned]
        specs.append(ProcessSpec("operator", SCRIPTED_OPERATOR_TARGET, {"drive": drive}))
    return specs
