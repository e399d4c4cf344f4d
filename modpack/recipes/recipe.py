"""A recipe file, loaded and checked field by field into typed objects.

    name: cloth_sim                   # optional; default: the file's name
    description: ...                  # optional
    out: ~/results/cloth              # optional; default: $XDG_DATA_HOME/modpack/recipes/<name>
    overrides: [robot=arx5, task=cloth]   # Hydra overrides every stage gets
    variants:                         # policy variants: train and deploy run once per variant
      head_cam: [task.cameras=[head]]
      all_cam: []
    stages:                           # run in this order
      - kind: record                  # a stage kind (see registry.py)
        id: record                    # optional; default: the kind (must be unique)
        episodes: 20                  # the kind's own fields
        overrides: [duration=20]      # this stage's Hydra overrides, after the recipe's
        options: [--yes]              # command-line options of the stage's command
        needs_person: "..."           # the runner stops before it and says this

Every problem is a RecipeError whose text is one line naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import yaml

from modpack.config.compose import did_you_mean
from modpack.recipes import registry

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")  # ids, variant and recipe names: folder names too
NAME_RULE = "letters, digits, _ . - (starting with a letter or digit)"


class RecipeError(Exception):
    """A recipe that cannot be used; str() is the one line shown to the user."""


@dataclass
class Stage:
    kind: str
    id: str
    index: int  # its place in the file's stages list (for messages: stages[index])
    overrides: list[str] = field(default_factory=list)
    options: list[str] = field(default_factory=list)
    needs_person: Optional[str] = None
    params: Any = None  # the kind's Params, checked

    @property
    def where(self) -> str:
        return f"stages[{self.index}] ({self.id})"


@dataclass
class Recipe:
    path: Path
    name: str
    stages: list[Stage]
    description: str = ""
    out: Optional[str] = None
    overrides: list[str] = field(default_factory=list)
    variants: dict[str, list[str]] = field(default_factory=dict)


TOP_FIELDS = ("name", "description", "out", "overrides", "variants", "stages")
STAGE_FIELDS = ("kind", "id", "overrides", "options", "needs_person")


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice (PyYAML keeps the last one silently)."""


def _no_duplicates(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"the key '{key}' is given twice", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _no_duplicates)


def load(path: Path | str) -> Recipe:
    """Read and check a recipe file."""
    path = Path(path).expanduser()
    shown = str(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise RecipeError(f"recipe {shown}: {err.strerror or err}") from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        if "expected ',' or ']'" in problem:  # [task.cameras=[head]]: YAML reads a list in a list
            problem += " (an override with brackets inside [...] needs quotes: ['task.cameras=[head]'], or one per line: - task.cameras=[head])"
        raise RecipeError(f"{shown}: not valid YAML: {where}{problem}") from None
    return parse(data, path)


def parse(data: Any, path: Path) -> Recipe:
    """A recipe from its YAML's data (`path` names it in messages and gives the default name)."""
    shown = str(path)
    if not isinstance(data, dict):
        raise RecipeError(f"{shown}: a recipe is a mapping with a stages: list")
    _known_fields(data, TOP_FIELDS, shown, "a recipe")
    name = _text(data, "name", shown) or path.stem
    if not NAME_RE.match(name):
        raise RecipeError(f"{shown}: name: '{name}' is not a usable name ({NAME_RULE})")
    overrides = _overrides(data.get("overrides"), f"{shown}: overrides")
    variants = _variants(data.get("variants"), shown)
    raw_stages = data.get("stages")
    if not isinstance(raw_stages, list) or not raw_stages:
        raise RecipeError(f"{shown}: stages: a list of at least one stage is needed (e.g. - kind: record), "
                          f"not {'an empty list' if raw_stages == [] else _kind_of(raw_stages)}")
    stages = [_stage(raw, k, shown) for k, raw in enumerate(raw_stages)]
    seen: dict[str, int] = {}
    for s in stages:
        if s.id in seen:
            raise RecipeError(f"{shown}: stages[{s.index}]: the id '{s.id}' is taken by stages[{seen[s.id]}]; "
                              "give one of them another id: (id: ...)")
        seen[s.id] = s.index
    recipe = Recipe(path=path, name=name, stages=stages, description=_text(data, "description", shown) or "",
                    out=_text(data, "out", shown), overrides=overrides, variants=variants)
    _no_owned_keys(recipe)
    return recipe


def _stage(raw: Any, index: int, shown: str) -> Stage:
    where = f"{shown}: stages[{index}]"
    if not isinstance(raw, dict):
        raise RecipeError(f"{where}: a stage is a mapping with a kind: (e.g. kind: train), not {_kind_of(raw)}")
    kind_name = raw.get("kind")
    known = registry.names()
    if not isinstance(kind_name, str) or not kind_name:
        raise RecipeError(f"{where}: kind: missing (known kinds: {', '.join(known)})")
    if kind_name not in known:
        raise RecipeError(f"{where}: unknown kind '{kind_name}' (known: {', '.join(known)})"
                          f"{did_you_mean(kind_name, known)}")
    kind = registry.get(kind_name)
    param_fields = [f.name for f in dataclasses.fields(kind.Params)]
    _known_fields(raw, STAGE_FIELDS + tuple(param_fields), where, f"a {kind_name} stage")
    stage_id = _text(raw, "id", where) or kind_name
    if not NAME_RE.match(stage_id):
        raise RecipeError(f"{where}: id: '{stage_id}' is not a usable id ({NAME_RULE})")
    where = f"{shown}: stages[{index}] ({stage_id})"
    options = _strings(raw.get("options"), f"{where}: options")
    for k, o in enumerate(options):
        if not o.startswith("-"):
            raise RecipeError(f"{where}: options[{k}]: '{o}' is no option (options start with -; "
                              "Hydra overrides go in overrides:)")
    stage = Stage(kind=kind_name, id=stage_id, index=index, overrides=_overrides(raw.get("overrides"), f"{where}: overrides"),
                  options=options, needs_person=_text(raw, "needs_person", where),
                  params=_params(kind.Params, raw, where))
    problem = kind.check_stage(stage)
    if problem:
        raise RecipeError(f"{where}: {problem}")
    return stage


def _params(cls: type, raw: dict, where: str) -> Any:
    """The kind's Params dataclass from the stage's fields: each typed and range-checked
    (a field's metadata may hold min and max)."""
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if f.name not in raw or raw[f.name] is None:
            if required:
                raise RecipeError(f"{where}: {f.name}: missing ({f.metadata.get('help', 'required')})")
            continue
        values[f.name] = _typed(raw[f.name], hints[f.name], f, f"{where}: {f.name}")
    return cls(**values)


def _typed(value: Any, hint: Any, f: dataclasses.Field, where: str) -> Any:
    wanted = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]  # Optional[int] -> int
    kind = wanted[0]
    ok = isinstance(value, kind) and not (kind is int and isinstance(value, bool))
    if not ok:
        raise RecipeError(f"{where}: {value!r} is not {_a(kind)}")
    low, high = f.metadata.get("min"), f.metadata.get("max")
    if (low is not None and value < low) or (high is not None and value > high):
        raise RecipeError(f"{where}: {value} is outside [{low if low is not None else '-inf'}, "
                          f"{high if high is not None else 'inf'}]")
    choices = f.metadata.get("choices")
    if choices is not None:
        options = list(choices() if callable(choices) else choices)
        if value not in options:
            raise RecipeError(f"{where}: unknown '{value}' (known: {', '.join(options)}){did_you_mean(value, options)}")
    return value


def _a(kind: type) -> str:
    return {int: "a whole number", bool: "true or false", str: "a text", float: "a number"}.get(kind, kind.__name__)


def _kind_of(value: Any) -> str:
    return "nothing" if value is None else f"{_a(type(value))} ({value!r})" if not isinstance(value, (list, dict)) \
        else ("a list" if isinstance(value, list) else "a mapping")


def _known_fields(raw: dict, known: tuple[str, ...], where: str, what: str) -> None:
    for key in raw:
        if key not in known:
            raise RecipeError(f"{where}: unknown field '{key}' ({what} has: {', '.join(known)})"
                              f"{did_you_mean(str(key), known)}")


def _text(raw: dict, key: str, where: str) -> Optional[str]:
    value = raw.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise RecipeError(f"{where}: {key}: {value!r} is not a text")
    return value.strip()


def _strings(value: Any, where: str) -> list[str]:
    if value is None:
        return []
    if not isinstance(value, list):
        raise RecipeError(f"{where}: a list is needed (e.g. [a, b]), not {_kind_of(value)}")
    for k, v in enumerate(value):
        if not isinstance(v, str) or not v:
            raise RecipeError(f"{where}[{k}]: {v!r} is not a text (quote it: '...')")
    return list(value)


def _overrides(value: Any, where: str) -> list[str]:
    """A list of Hydra overrides, each parsed by Hydra's own parser (composing comes later)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    found = _strings(value, where)
    parser = OverridesParser.create()
    for k, o in enumerate(found):
        try:
            parser.parse_override(o)
        except HydraException as err:
            raise RecipeError(f"{where}[{k}]: cannot parse '{o}': {str(err).strip().splitlines()[0]}") from None
    return found


def override_key(override: str) -> str:
    """The key an override sets: `+task.cameras=[head]` -> task.cameras."""
    return override.split("=", 1)[0].lstrip("+~").split("@", 1)[0]


def _variants(value: Any, shown: str) -> dict[str, list[str]]:
    if value is None:
        return {}
    if not isinstance(value, dict) or not value:
        raise RecipeError(f"{shown}: variants: a mapping of name: [overrides] is needed, not {_kind_of(value)}")
    out = {}
    for name, overrides in value.items():
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise RecipeError(f"{shown}: variants: '{name}' is not a usable name ({NAME_RULE})")
        out[name] = _overrides(overrides, f"{shown}: variants.{name}")
    return out


def _no_owned_keys(recipe: Recipe) -> None:
    """The runner sets where each stage reads and writes (record.root, train.out, ...): an
    override of one of those keys would break the results folder's layout."""
    owned = {key: kind for kind in registry.names() for key in registry.get(kind).owned}
    places = [(f"{recipe.path}: overrides", recipe.overrides, owned)]
    places += [(f"{recipe.path}: variants.{v}", o, owned) for v, o in recipe.variants.items()]
    places += [(f"{recipe.path}: {s.where}: overrides", s.overrides,
                {k: s.kind for k in registry.get(s.kind).owned}) for s in recipe.stages]
    for where, overrides, keys in places:
        for k, o in enumerate(overrides):
            key = override_key(o)
            hit = next((own for own in keys if key == own or key.startswith(own + ".")), None)
            if hit:
                hint = registry.get(keys[hit]).owned[hit]
                raise RecipeError(f"{where}[{k}]: {o}: the recipe runner sets {hit} ({hint}); remove it")
