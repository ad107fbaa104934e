"""Plugin registry over Python entry points.

Each group has one constant. Built-in hands and strategies register through this
project's own entry points, exactly as a third party would. Discovery is lazy:
entry points are listed on first use and a plugin is imported only when loaded.
A plugin that fails to import or validate is reported with its name, distribution
and error; it never stops the others from loading.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

from nicag.errors import DuplicatePluginError, PluginError, UnknownPluginError

HANDS = "nicag.hands"
STRATEGIES = "nicag.strategies"
OBJECT_SETS = "nicag.object_sets"
SYNTHESIZERS = "nicag.synthesizers"


# The registry knows group names and the shape of what each group's entry points name,
# not the classes they make: the module that owns a group's type adds the check against
# it (`set_validator`), e.g. nicag.hand for hands and nicag.cl for strategies.

def _made_by_factory(obj: Any, name: str):
    """A hand entry point names a zero-argument factory (or the value itself): its result."""
    return obj() if callable(obj) else obj


def _a_class(obj: Any, name: str):
    if not isinstance(obj, type):
        raise PluginError(f"strategy plugin {name!r} must be a class, got {type(obj).__name__}")
    return obj


def _validate_object_set(obj: Any, name: str):
    if not callable(obj):
        raise PluginError(f"object-set plugin {name!r} must be a callable (a factory taking keyword parameters)")
    return obj


def _validate_synthesizer(obj: Any, name: str):
    if not callable(obj):
        raise PluginError(f"synthesizer plugin {name!r} must be a class or factory taking (hand, config)")
    return obj


# group -> validator(obj, name) returning the usable object (for hands: what the factory makes)
_VALIDATORS: dict[str, Callable[[Any, str], Any]] = {
    HANDS: _made_by_factory,
    STRATEGIES: _a_class,
    OBJECT_SETS: _validate_object_set,
    SYNTHESIZERS: _validate_synthesizer,
}
# group -> the owning module's check of the usable object, run after the group's validator
_TYPE_CHECKS: dict[str, Callable[[Any, str], None]] = {}


# named tuples, not dataclasses: `import nicag` imports this module, and dataclasses
# would bring inspect and ast with it into every start of the command line
class PluginInfo(NamedTuple):
    """One discovered plugin: where it comes from, before it is loaded."""

    group: str
    name: str
    value: str  # "module:attribute", or "<registered>" for register()
    distribution: str

    def describe(self) -> str:
        return f"{self.name} ({self.value}, from {self.distribution})"


class PluginReport(NamedTuple):
    """The outcome of loading one plugin."""

    info: PluginInfo
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


_discovered: dict[str, dict[str, list[tuple[PluginInfo, Any]]]] = {}
_registered: dict[str, dict[str, tuple[PluginInfo, Any]]] = {}
_loaded: dict[tuple[str, str], Any] = {}


def define_group(group: str, validator: Callable[[Any, str], Any]) -> None:
    """Add a plugin group: `validator(obj, name)` returns the usable object or raises."""
    _VALIDATORS[group] = validator


def set_validator(group: str, check: Callable[[Any, str], None]) -> None:
    """Check every usable object of `group` with `check(obj, name)` (raising on a bad
    one), after the group's own validator. The module that owns the group's type calls
    it when imported; plugins of the group loaded before are checked again on next use."""
    group = resolve_group(group)
    _TYPE_CHECKS[group] = check
    for key in [key for key in _loaded if key[0] == group]:
        del _loaded[key]


def groups() -> tuple[str, ...]:
    return tuple(_VALIDATORS)


def resolve_group(group: str) -> str:
    """'hands' or 'nicag.hands' -> 'nicag.hands'; unknown groups raise."""
    full = group if group.startswith("nicag.") else f"nicag.{group}"
    if full not in _VALIDATORS:
        raise UnknownPluginError(f"unknown plugin group {group!r}; groups: {', '.join(sorted(_VALIDATORS))}")
    return full


def refresh() -> None:
    """Forget discovered entry points and loaded plugins (after installing a package)."""
    _discovered.clear()
    _loaded.clear()


def _entry_points(group: str) -> dict[str, list[tuple[PluginInfo, Any]]]:
    if group not in _discovered:
        found: dict[str, list[tuple[PluginInfo, Any]]] = {}
        from importlib import metadata  # here, not at the top: `import nicag` (which imports this) stays fast

        for ep in metadata.entry_points(group=group):
            dist = ep.dist.name if getattr(ep, "dist", None) is not None else "<unknown>"
            info = PluginInfo(group, ep.name, ep.value, dist)
            same = found.setdefault(ep.name, [])
            if not any(i.value == info.value for i, _ in same):  # one distribution seen twice on sys.path
                same.append((info, ep))
        _discovered[group] = found
    return _discovered[group]


def available(group: str) -> list[PluginInfo]:
    """Every plugin of the group, without importing any of them."""
    group = resolve_group(group)
    infos = [info for entries in _entry_points(group).values() for info, _ in entries]
    infos += [info for info, _ in _registered.get(group, {}).values()]
    return sorted(infos, key=lambda i: (i.name, i.distribution))


def names(group: str) -> list[str]:
    """Sorted plugin names of a group ('hands' or 'nicag.hands', ...)."""
    return sorted({info.name for info in available(group)})


def register(group: str, name: str, obj: Any, *, replace: bool = False) -> None:
    """Register a plugin from code (a notebook, a test) instead of an entry point."""
    group = resolve_group(group)
    if not replace and (name in _entry_points(group) or name in _registered.get(group, {})):
        raise DuplicatePluginError(f"a plugin named {name!r} already exists in {group}")
    _registered.setdefault(group, {})[name] = (PluginInfo(group, name, "<registered>", "<registered>"), obj)
    _loaded.pop((group, name), None)


def unregister(group: str, name: str) -> None:
    group = resolve_group(group)
    _registered.get(group, {}).pop(name, None)
    _loaded.pop((group, name), None)


def load(group: str, name: str) -> Any:
    """Import, validate and return a plugin (for nicag.hands: the HandSpec it makes)."""
    group = resolve_group(group)
    key = (group, name)
    if key in _loaded:
        return _loaded[key]
    entries = list(_entry_points(group).get(name, []))
    if name in _registered.get(group, {}):
        entries.append(_registered[group][name])
    if not entries:
        known = names(group)
        import difflib

        close = difflib.get_close_matches(name, known, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UnknownPluginError(
            f"no plugin {name!r} in {group}; available: {', '.join(known) or 'none'}{hint}"
        )
    if len(entries) > 1:
        raise DuplicatePluginError(
            f"plugin name {name!r} in {group} is claimed by "
            + " and ".join(info.describe() for info, _ in entries)
        )
    info, source = entries[0]
    try:
        from importlib import metadata  # imported already by _entry_points

        obj = source.load() if isinstance(source, metadata.EntryPoint) else source
        usable = _VALIDATORS[group](obj, name)
        if group in _TYPE_CHECKS:
            _TYPE_CHECKS[group](usable, name)
    except Exception as exc:
        raise PluginError(
            f"plugin {name!r} in {group} (distribution {info.distribution}) failed to load: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    _loaded[key] = usable
    return usable


def validate(group: str | None = None) -> list[PluginReport]:
    """Load every plugin (of one group, or all) and report each outcome; never raises."""
    reports = []
    for g in [resolve_group(group)] if group else sorted(_VALIDATORS):
        for name in names(g):
            infos = [i for i in available(g) if i.name == name]
            try:
                load(g, name)
                reports.append(PluginReport(infos[0]))
            except PluginError as exc:
                for info in infos:
                    reports.append(PluginReport(info, str(exc)))
    return reports
