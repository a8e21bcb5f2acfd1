"""The rig composition: the devices one rig file names, made from its description.

:func:`build_rig` is the one place where a rig file (:class:`angvel.instrument.acquire.rig.RigConfig`)
becomes devices, for every caller: ``angvel measure``, ``angvel daemon`` and the lab window take
its :attr:`Rig.daq`; ``angvel validate`` and the wizard take :meth:`Rig.open_validation`. It is
composition, so it lives with the drivers (or the command-line layer), never in
``instrument``'s engine: this module imports concrete and simulated drivers, and of
``instrument`` only the base errors — the rig description is read by its attributes
(:class:`RigDescription`), not imported.

What is made (the rig loader has already checked that the devices go together):

* ``[daq]``: the DAQ registry's driver (:func:`angvel.drivers.daq.create_driver`) with
  ``daq.options``, closed. On the virtual bench (``dmd.kind = "simulated"``) with
  ``daq.driver = "bench"`` it is a bench DAQ sampling *this* rig's bench — one bench, so what
  its SLM shows and its DMD plays is what the DAQ measures.
* the validation rig: on the virtual bench a :class:`~angvel.drivers.bench.VirtualBench`
  (``rig.imperfections``, ``rig.seed``, ``rig.clock``; a ``qt`` SLM also shows every hologram on
  its screen), which records with its own photodetector DAQ whatever ``[daq]`` is (the
  simulated mirrors light only the bench's detector); otherwise a
  :class:`~angvel.drivers.bench.HardwareRig` of the Qt SLM (none for ``slm.kind = "external"``),
  the LightCrafter 4500 over USB, its video port on a screen and the ``[daq]`` driver.
* a rig of simulated devices behind their real transports (``dmd.transport = "emulated"``,
  :attr:`~angvel.instrument.acquire.rig.RigConfig.simulated_devices`): the same hardware rig's
  devices — the Qt SLM, the LightCrafter 4500 driver (over pyusb, on the DLPC350 emulator's
  backend), the Qt video port, the simulated DAQ on a pseudo-terminal — joined by one
  :class:`~angvel.drivers.bench.coupled.CoupledLight`: plugged into the two screens
  (:meth:`Rig.screen_sink`), it turns what they show into the light its simulated photodetector
  gives the DAQ, with the virtual bench's optics (``rig.imperfections``, ``rig.seed``). The live
  path's DAQ is that DAQ: it records the detector (dark while no video plays).

Devices are found by their section's name in the kind's device registry
(:mod:`angvel.drivers.registry`: :func:`~angvel.drivers.daq.driver_registry`,
:func:`~angvel.drivers.slm.slm_registry`, :func:`~angvel.drivers.dmd.dmd_registry`,
:func:`~angvel.drivers.dmd.display_registry`). A third-party ``[slm]``, ``[dmd]`` or
``[display]`` kind (an entry point, docs/devices.md) is made by its class's
``from_rig(section)``, which returns the device closed; it takes the place of the Qt SLM, the
LightCrafter or the Qt video port in a hardware rig (and a third-party SLM shows the virtual
bench's holograms as a ``qt`` one does).

Nothing real is opened by :func:`build_rig`: real devices are made closed, and the validation
rig is made — its devices opened — by :meth:`Rig.open_validation`. Close the rig with
:meth:`Rig.close` (or use it as a context manager).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from angvel.drivers.bench.base import ValidationRig
from angvel.drivers.daq import create_driver
from angvel.drivers.daq.base import DaqDriver
from angvel.drivers.daq.errors import DaqError
from angvel.instrument.errors import AngvelError, RigConfigError

if TYPE_CHECKING:
    from angvel.drivers.bench.coupled import CoupledLight
    from angvel.drivers.bench.imperfections import BenchOptics
    from angvel.drivers.bench.virtual import VirtualBench

__all__ = ["Rig", "RigDescription", "build_rig"]

log = logging.getLogger(__name__)

#: ``daq.driver`` of the bench DAQ (:class:`angvel.drivers.daq.sim.bench.BenchDaq`).
BENCH_DRIVER = "bench"
#: Where the screens a rig of simulated devices needs are described for Qt's offscreen platform.
SIMULATED_SCREENS = "docs/rigs/simulated-screens.json"


class RigDescription(Protocol):
    """What the composition reads of a rig: the attributes of
    :class:`angvel.instrument.acquire.rig.RigConfig` it uses (``daq``, ``slm``, ``dmd`` and
    ``display`` are that class's sections, None when the file has no such section)."""

    @property
    def name(self) -> str:
        """The rig's name."""

    @property
    def source(self) -> str:
        """The file it came from ("" for a built-in rig)."""

    @property
    def daq(self) -> Any:
        """``[daq]``: ``driver`` (registry name), ``options`` (the driver's keyword options)."""

    @property
    def slm(self) -> Any:
        """``[slm]``: ``kind``, ``model``, ``screen``, ``serial``, ``settle_s``; or None."""

    @property
    def dmd(self) -> Any:
        """``[dmd]``: ``kind``, ``transport``; or None."""

    @property
    def display(self) -> Any:
        """``[display]``: ``kind``, ``screen``; or None."""

    @property
    def seed(self) -> int:
        """Seed of the virtual bench's noise."""

    @property
    def clock(self) -> str:
        """The virtual bench's clock, ``free`` or ``paced``."""

    @property
    def imperfections(self) -> str:
        """The virtual bench's imperfections, ``default`` or ``none``."""

    @property
    def is_virtual(self) -> bool:
        """True when the DMD is simulated (the virtual bench)."""

    @property
    def simulated_devices(self) -> bool:
        """True for a rig of simulated devices behind their real transports."""

    def require_validation(self) -> None:
        """Raise RigConfigError naming the missing section if the rig cannot validate."""


class Rig:
    """The devices of one rig file, as :func:`build_rig` makes them (module docstring).

    ``config`` is the rig description; :attr:`daq` the ``[daq]`` driver (closed until the live
    path opens it); :attr:`slm`, :attr:`dmd`, :attr:`display` the devices of those sections;
    :meth:`open_validation` the validation rig; :attr:`light` the simulated light of a rig of
    simulated devices (None otherwise). Use as a context manager or call :meth:`close`.
    """

    def __init__(self, config: RigDescription, daq: DaqDriver, *, slm: Any = None, dmd: Any = None,
                 display: Any = None, bench: VirtualBench | None = None,
                 make_bench: Callable[[], VirtualBench] | None = None, light: CoupledLight | None = None) -> None:
        self.config = config
        self.daq = daq
        self._slm, self._dmd, self._display = slm, dmd, display
        self.light = light
        self._bench = bench
        self._make_bench = make_bench  # the virtual bench, made on first use (None: not virtual)
        self._validation: ValidationRig | None = bench

    @property
    def is_virtual(self) -> bool:
        """True for the virtual bench (its SLM, DMD and video port are simulated)."""
        return self._make_bench is not None

    def _the_bench(self) -> VirtualBench:
        if self._bench is None:
            assert self._make_bench is not None  # only asked for on the virtual bench
            self._bench = self._make_bench()
            self._validation = self._bench
        return self._bench

    @property
    def slm(self) -> Any:
        """The ``[slm]`` device (a :class:`~angvel.drivers.slm.base.SpatialLightModulator`):
        the Qt SLM of ``kind = "qt"`` (closed until the validation rig opens it), on the
        virtual bench with ``kind = "simulated"`` the bench's simulated SLM (the bench is made,
        its simulated devices open, on first use); None for an external SLM or without ``[slm]``."""
        slm = self.config.slm
        if self._slm is None and self.is_virtual and slm is not None and slm.kind == "simulated":
            return self._the_bench().slm
        return self._slm

    @property
    def dmd(self) -> Any:
        """The ``[dmd]`` device (a :class:`~angvel.drivers.dmd.base.DmdDevice`): the
        LightCrafter 4500 over USB (closed until the validation rig opens it), on the virtual
        bench the bench's LightCrafter driver on the emulated DLPC350; None without ``[dmd]``."""
        return self._the_bench().dmd if self.is_virtual else self._dmd

    @property
    def display(self) -> Any:
        """The ``[display]`` device, the DMD's video port: a Qt window on a screen (closed
        until the validation rig opens it), on the virtual bench the emulator's in-process
        port; None without ``[display]``."""
        return self._the_bench().port if self.is_virtual else self._display

    def screen_sink(self, role: str) -> Any:
        """What is plugged into the screen of ``role`` ("slm" or "display"): on a rig of
        simulated devices the :attr:`light`'s sink (an SLM or video port made elsewhere for
        this rig — the wizard's, on the GUI thread — is given it), else None (a real device
        reads a real screen)."""
        return self.light.screen_sink(role) if self.light is not None else None

    def open_validation(self, *, slm: Any = None, display: Any = None) -> ValidationRig:
        """The validation rig, its devices open (made on the first call, the same object
        after): the virtual bench, or a hardware rig of :attr:`slm`, :attr:`dmd`,
        :attr:`display` and :attr:`daq` — ``slm`` and ``display``, when given, in place of the
        rig's own (closed) ones (the wizard's Qt windows on the GUI thread, made with
        :meth:`screen_sink`). Raises RigConfigError naming the missing section for a rig
        without ``[slm]``, ``[dmd]`` or ``[display]``, and the devices' own errors when one
        cannot be opened (those opened are closed again)."""
        if self._validation is not None:
            return self._validation
        self.config.require_validation()
        if self.is_virtual:
            return self._the_bench()
        from angvel.drivers.bench.hardware import HardwareRig

        devices = (slm if slm is not None else self._slm, self._dmd,
                   display if display is not None else self._display, self.daq)
        try:
            if self.light is None:
                self._validation = HardwareRig(*devices)
            else:
                self._validation = HardwareRig(*devices, name="simulated devices", details=self._about_light,
                                               closing=(self.light,))
        except BaseException as exc:
            for dev in devices:
                if dev is not None:
                    _close_quietly(dev)
            _hint_screens(self.config, exc)
            raise
        return self._validation

    def _about_light(self) -> dict:
        """The report's lines of a rig of simulated devices."""
        assert self.light is not None
        s, d = self.config.slm, self.config.display
        return {
            "slm": f"{s.model} as a Qt window on screen {s.screen!r}, read back by a simulated panel",
            "dmd": "LightCrafter4500 driver over pyusb on the emulated DLPC350, its video port a Qt window "
                   f"on screen {d.screen!r}",
            "daq": f"{self.config.daq.driver}: the simulated DAQ on a pseudo-terminal, sampling the simulated "
                   "photodetector",
            **self.light.describe(),
        }

    def close(self) -> None:
        """Close every device made (idempotent): the validation rig if it was opened, the DAQ,
        the real devices and the simulated light."""
        validation, self._validation, self._bench = self._validation, None, None
        if validation is not None:
            validation.close()
        for dev in (self.daq, self._slm, self._dmd, self._display, self.light):
            if dev is not None:
                dev.close()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _close_quietly(dev: Any) -> None:
    try:
        dev.close()
    except Exception as exc:  # closing after a failed open: say so, go on closing the others
        log.warning("closing %r after a failed open: %s", dev, exc)


def _hint_screens(config: RigDescription, exc: BaseException) -> None:
    """A screen a rig of simulated devices needs is missing: add to the message how to make them."""
    from angvel.drivers.display.errors import ScreenNotFoundError

    if config.simulated_devices and isinstance(exc, ScreenNotFoundError) and exc.args:
        exc.args = (f"{exc.args[0]}; a rig of simulated devices needs the screens its [slm] and [display] name, "
                    f"e.g. offscreen ones: QT_QPA_PLATFORM=offscreen:configfile={SIMULATED_SCREENS}",
                    *exc.args[1:])


def _where(config: RigDescription) -> str:
    return config.source or "rig"


def _registry_daq(config: RigDescription) -> DaqDriver:
    """The ``[daq]`` driver from the registry. Raises RigConfigError naming ``daq.options``."""
    try:
        return create_driver(config.daq.driver, **dict(config.daq.options))
    except DaqError as exc:
        raise RigConfigError(f"{_where(config)}: daq.options: {exc}") from exc


def _registered(section: str, registry_of: Callable[[], Any], kind: str) -> Any:
    """The class or factory of ``kind`` in a device registry. Raises RigConfigError naming
    ``<section>.kind``."""
    try:
        return registry_of().lookup(kind)
    except AngvelError as exc:
        raise RigConfigError(f"{section}.kind: {exc}") from exc


def _third_party(config: RigDescription, section: str, registry_of: Callable[[], Any]) -> Any:
    """The device of a third-party ``kind`` of ``[section]``, closed: its class's
    ``from_rig(section)``. Raises RigConfigError naming ``<section>.kind``."""
    desc = getattr(config, section)
    factory = _registered(f"{_where(config)}: {section}", registry_of, desc.kind)
    make = getattr(factory, "from_rig", None)
    if make is None:
        raise RigConfigError(f"{_where(config)}: {section}.kind: third-party {section} {desc.kind!r} "
                             f"({registry_of().origin(desc.kind)}) has no from_rig(section) to make it")
    return make(desc)


def _is_builtin(registry_of: Callable[[], Any], kind: str) -> bool:
    return bool(registry_of().is_builtin(kind))


def _slm_registry() -> Any:
    from angvel.drivers.slm import slm_registry

    return slm_registry()


def _dmd_registry() -> Any:
    from angvel.drivers.dmd import dmd_registry

    return dmd_registry()


def _display_registry() -> Any:
    from angvel.drivers.dmd import display_registry

    return display_registry()


def _real_slm(config: RigDescription) -> Any:
    """The ``[slm]`` device made here, closed: the Qt SLM for ``kind = "qt"``, a third-party
    kind's; None for ``simulated`` (the bench's), ``external`` or no ``[slm]``."""
    slm = config.slm
    if slm is None or slm.kind in ("simulated", "external"):
        return None
    if slm.kind == "qt":
        return _qt_slm(config)
    return _third_party(config, "slm", _slm_registry)


def _dmd_device(config: RigDescription, **options: Any) -> Any:
    """The ``[dmd]`` device of a hardware rig, closed (the LightCrafter with ``options``)."""
    if _is_builtin(_dmd_registry, config.dmd.kind):
        return _registered(f"{_where(config)}: dmd", _dmd_registry, config.dmd.kind)(**options)
    return _third_party(config, "dmd", _dmd_registry)


def _video_port(config: RigDescription, **options: Any) -> Any:
    """The ``[display]`` device of a hardware rig, closed (the Qt video port on its screen)."""
    display = config.display
    if _is_builtin(_display_registry, display.kind):
        return _registered(f"{_where(config)}: display", _display_registry, display.kind)(display.screen, **options)
    return _third_party(config, "display", _display_registry)


def _qt_slm(config: RigDescription, sink: Any = None) -> Any:
    """The ``qt`` SLM of ``[slm]``, closed, ``sink`` plugged into its screen. Raises
    RigConfigError naming ``slm.model``."""
    from angvel.instrument.optics.slm_models import slm_model

    QtSLM = _registered(f"{_where(config)}: slm", _slm_registry, "qt")

    s = config.slm
    try:
        return QtSLM(slm_model(s.model), s.screen, serial=s.serial, settle_s=s.settle_s, sink=sink)
    except AngvelError as exc:
        raise RigConfigError(f"{_where(config)}: slm.model: {exc}") from exc


def _simulated_devices(config: RigDescription, optics: BenchOptics | None) -> Rig:
    """A rig of simulated devices behind their real transports (module docstring), closed."""
    from angvel.drivers.bench.coupled import CoupledLight
    from angvel.drivers.bench.imperfections import BenchImperfections, BenchOptics
    from angvel.drivers.daq.sim.pty import SimSerialDaqDriver

    light = CoupledLight(BenchImperfections.named(config.imperfections), optics or BenchOptics(),
                         np.random.default_rng(config.seed), panel=config.slm.model)
    try:
        daq = SimSerialDaqDriver.on_signal(light, **dict(config.daq.options))
        slm = _qt_slm(config, light.slm_screen)
    except DaqError as exc:
        light.close()
        raise RigConfigError(f"{_where(config)}: daq.options: {exc}") from exc
    except BaseException:
        light.close()
        raise
    try:
        port = _video_port(config, sink=light.video_screen)
        dmd = _dmd_device(config, backend=light.backend)
    except BaseException:
        light.close()
        raise
    return Rig(config, daq, slm=slm, dmd=dmd, display=port, light=light)


def build_rig(config: RigDescription, *, optics: BenchOptics | None = None) -> Rig:
    """The devices ``config`` (a :class:`angvel.instrument.acquire.rig.RigConfig`) names, as a
    :class:`Rig`; nothing real is opened (module docstring). ``optics``: the virtual bench's
    layout (default :class:`~angvel.drivers.bench.BenchOptics`). Raises RigConfigError naming
    ``daq.options`` for options the DAQ driver refuses and ``slm.model`` for a panel a Qt
    window cannot show. On a rig of simulated devices ``optics`` is its light's layout."""
    if config.simulated_devices:
        return _simulated_devices(config, optics)
    real_slm = _real_slm(config)
    if config.is_virtual:
        from angvel.drivers.bench.imperfections import BenchImperfections
        from angvel.drivers.bench.virtual import VirtualBench
        from angvel.drivers.daq.sim.bench import BenchDaq

        def make_bench() -> VirtualBench:
            if config.daq.driver != BENCH_DRIVER:
                # the simulated mirrors send light only to the bench's own detector
                log.info("validation on the virtual bench records the bench's photodetector; "
                         "daq.driver = %r is the live path's DAQ", config.daq.driver)
            return VirtualBench(BenchImperfections.named(config.imperfections), optics,
                                np.random.default_rng(config.seed), paced=config.clock == "paced",
                                real_slm=real_slm)

        if config.daq.driver == BENCH_DRIVER:  # the live path's DAQ is this rig's bench's
            bench = make_bench()
            try:
                daq: DaqDriver = BenchDaq.on_bench(bench, **dict(config.daq.options))
            except (DaqError, TypeError) as exc:
                bench.close()
                raise RigConfigError(f"{_where(config)}: daq.options: bench DAQ: {exc}") from exc
            return Rig(config, daq, slm=real_slm, bench=bench, make_bench=make_bench)
        return Rig(config, _registry_daq(config), slm=real_slm, make_bench=make_bench)
    daq = _registry_daq(config)
    if config.dmd is None:  # a rig for the live path only
        return Rig(config, daq)
    port = _video_port(config) if config.display is not None else None
    return Rig(config, daq, slm=real_slm, dmd=_dmd_device(config), display=port)
