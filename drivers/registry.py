"""One registry per device kind: short name → device class (or factory), built-in or third-party.

A :class:`DeviceRegistry` is a read-only mapping of the names a rig file may give
(``[daq] driver``, ``[slm] kind``, ``[dmd] kind``, ``[display] kind``) to what makes the device:

* the built-in devices, named as ``"module:attribute"`` and imported only when their name is
  looked up (so that a registry lists real drivers without importing pyusb, nidaqmx or Qt);
* third-party devices, found through the entry points of the kind's group (:data:`GROUPS`:
  ``angvel.daq_drivers``, ``angvel.slm_drivers``, ``angvel.dmd_drivers``,
  ``angvel.display_drivers``), as ``angvel`` finds its third-party commands. They are loaded when
  the registry is made (each kind's lookup makes one when asked for, never on import): one that
  fails to load is left out with one warning line in the log (once per process); one whose
  name is a built-in's is refused — the registry is not made, the error names both.

Each kind's package has its lookup: :func:`angvel.drivers.daq.driver_registry`,
:func:`angvel.drivers.slm.slm_registry`, :func:`angvel.drivers.dmd.dmd_registry`,
:func:`angvel.drivers.dmd.display_registry` (the display is the DMD's video port). Errors are the kind's own exception type
(:meth:`DeviceRegistry.lookup`: the unknown name and the known ones). See docs/devices.md,
"Third-party drivers".
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Iterator, Mapping
from typing import Any

__all__ = ["GROUPS", "DeviceRegistry", "external_device"]

log = logging.getLogger(__name__)

#: The entry-point group of each device kind's third-party drivers.
GROUPS = {
    "daq": "angvel.daq_drivers",
    "slm": "angvel.slm_drivers",
    "dmd": "angvel.dmd_drivers",
    "display": "angvel.display_drivers",
}

#: Entry points already reported as failing to load, (group, name, value): one log line each.
_REPORTED: set[tuple[str, str, str]] = set()


def external_device(*args: Any, **kwargs: Any) -> None:
    """The factory of a device angvel does not drive (``slm.kind = "external"``): none."""
    return None


def _import(target: str) -> Any:
    module, _, attr = target.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


def _distribution(ep: Any) -> str:
    dist = getattr(ep, "dist", None)
    return f"distribution {dist.name!r}" if dist is not None and getattr(dist, "name", None) else "unknown distribution"


class DeviceRegistry(Mapping[str, Any]):
    """Short name → device class or factory of one device kind (module docstring).

    ``kind``: what a name names, for messages ("DAQ driver", "SLM kind", ...); ``builtins``:
    name → ``"module:attribute"`` (imported on first lookup) or the object itself; ``group``:
    the entry-point group of third-party drivers (None: built-ins only); ``error``: the kind's
    exception type. Iterates the built-in names in their order, then the third-party ones.
    Raises ``error`` when a third-party name clashes with a built-in's.
    """

    def __init__(self, kind: str, builtins: Mapping[str, Any], group: str | None,
                 error: type[Exception]) -> None:
        self.kind, self.group, self.error = kind, group, error
        self._builtins = dict(builtins)
        self._loaded: dict[str, Any] = {}
        self._third_party: dict[str, str] = {}  # name → where it comes from, for messages
        if group is not None:
            self._load_entry_points(group)

    def _load_entry_points(self, group: str) -> None:
        from importlib.metadata import entry_points

        for ep in entry_points(group=group):
            where = f"entry point {ep.name!r} = {ep.value!r} of {_distribution(ep)} (group {group!r})"
            if ep.name in self._builtins:
                raise self.error(f"{self.kind} {ep.name!r} of {where} clashes with the built-in {self.kind} "
                                 f"{ep.name!r} ({self._builtin_target(ep.name)}); rename the entry point")
            if ep.name in self._third_party:
                raise self.error(f"{self.kind} {ep.name!r} of {where} clashes with {self._third_party[ep.name]}")
            try:
                obj = ep.load()
            except Exception as exc:  # a broken plugin must not take the built-in devices down
                key = (group, ep.name, ep.value)
                if key not in _REPORTED:
                    _REPORTED.add(key)
                    log.warning("%s %r of %s failed to load, left out: %s: %s", self.kind, ep.name, where,
                                type(exc).__name__, exc)
                continue
            self._third_party[ep.name] = where
            self._loaded[ep.name] = obj

    def _builtin_target(self, name: str) -> str:
        target = self._builtins[name]
        return target if isinstance(target, str) else getattr(target, "__qualname__", repr(target))

    def origin(self, name: str) -> str:
        """Where ``name`` comes from: "built-in (module:attribute)" or its entry point."""
        if name in self._builtins:
            return f"built-in ({self._builtin_target(name)})"
        if name in self._third_party:
            return self._third_party[name]
        raise self._unknown(name)

    def is_builtin(self, name: str) -> bool:
        """True for a built-in name (False for a third-party or unknown one)."""
        return name in self._builtins

    @property
    def builtin_names(self) -> tuple[str, ...]:
        """The built-in names, in their order."""
        return tuple(self._builtins)

    def _unknown(self, name: str) -> Exception:
        return self.error(f"unknown {self.kind} {name!r}; known: {', '.join(sorted(self))}")

    def lookup(self, name: str) -> Any:
        """The class or factory of ``name``. Raises the kind's error naming an unknown name and
        the known ones, or a built-in that cannot be imported."""
        if name not in self:
            raise self._unknown(name)
        try:
            return self[name]
        except ImportError as exc:
            raise self.error(f"{self.kind} {name!r} cannot be imported: {exc}") from exc

    def __getitem__(self, name: str) -> Any:
        if name in self._loaded:
            return self._loaded[name]
        target = self._builtins[name]  # KeyError for an unknown name, as a mapping does
        obj = _import(target) if isinstance(target, str) else target
        self._loaded[name] = obj
        return obj

    def __contains__(self, name: object) -> bool:
        return name in self._builtins or name in self._third_party

    def __iter__(self) -> Iterator[str]:
        yield from self._builtins
        yield from self._third_party

    def __len__(self) -> int:
        return len(self._builtins) + len(self._third_party)

    def __repr__(self) -> str:
        return f"DeviceRegistry({self.kind!r}: {', '.join(self)})"
