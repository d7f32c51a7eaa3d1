"""Loader for the compiled milsim plugins (``milsim.hydraulic_valve``, ``milsim.linear_actuator``,
``milsim.engine_vibration``), and what the library says about them.

``import mujoco`` calls :func:`load` through the ``mujoco.plugins`` entry point, and
``import milsim`` calls it again; loading is idempotent. The shared library is located with
:mod:`importlib.resources`, which also finds it in editable installs.

One source of truth: the valve's config attributes (:data:`ATTRIBUTES`, :data:`DEFAULTS`,
:data:`RANGES`) and the state layouts of the plugins (:data:`LAYOUTS`: the names, units, kinds and
meanings of each ``plugin_state`` and ``act`` entry, in index order) are read from the compiled library
through its C API (``api.cc``), never copied by hand. ``tests/test_plugin.py`` checks the layouts against
the enums of the C++ headers.
"""

from __future__ import annotations

import ctypes
import importlib.resources
import threading
from dataclasses import dataclass

PLUGIN_NAME = "milsim.hydraulic_valve"
LINEAR_ACTUATOR_NAME = "milsim.linear_actuator"
LIBRARY_NAME = "libmilsim_hydraulic.so"

_lock = threading.Lock()
_handle: ctypes.CDLL | None = None


def library_path() -> str:
    """Return the path of the compiled plugin library.

    Raises
    ------
    FileNotFoundError
        If the package was not built (install it with ``pip install -e .``).
    """
    for entry in importlib.resources.files(__name__).iterdir():
        if entry.name == LIBRARY_NAME:
            with importlib.resources.as_file(entry) as path:
                return str(path)
    raise FileNotFoundError(
        f"{LIBRARY_NAME} is not installed beside milsim.plugin; build it with `pip install -e .`"
    )


def load() -> None:
    """Load the plugin library once; its constructor registers the plugin with MuJoCo."""
    global _handle
    with _lock:
        if _handle is None:
            _handle = ctypes.CDLL(library_path(), mode=ctypes.RTLD_GLOBAL)


def extension(name: str, compiled: bool | None = None):
    """The compiled loop extension ``milsim.plugin.<name>`` (``_rths``, ``_lockstep``) as a loop's ``compiled``
    option asks for it: True, the module (a ValueError if it is not built); False, None (the numpy path);
    None, the module where it is built, else None."""
    import importlib

    if compiled is not None and not compiled:
        return None
    try:
        return importlib.import_module(f"{__name__}.{name}")
    except ImportError as exc:
        if compiled:
            raise ValueError(f"compiled=True needs {__name__}.{name}, not built here ({exc}); reinstall milsim "
                             "(pip install -e .)") from None
        return None


def _introspect() -> tuple[tuple[str, ...], dict[str, float], dict[str, str]]:
    load()
    lib = _handle
    lib.milsim_hydraulic_attribute_count.restype = ctypes.c_int
    lib.milsim_hydraulic_attribute_key.restype = ctypes.c_char_p
    lib.milsim_hydraulic_attribute_key.argtypes = [ctypes.c_int]
    lib.milsim_hydraulic_attribute_default.restype = ctypes.c_double
    lib.milsim_hydraulic_attribute_default.argtypes = [ctypes.c_int]
    lib.milsim_hydraulic_attribute_range.restype = ctypes.c_char_p
    lib.milsim_hydraulic_attribute_range.argtypes = [ctypes.c_int]
    count = lib.milsim_hydraulic_attribute_count()
    keys = tuple(lib.milsim_hydraulic_attribute_key(i).decode() for i in range(count))
    defaults = {k: lib.milsim_hydraulic_attribute_default(i) for i, k in enumerate(keys)}
    ranges = {k: lib.milsim_hydraulic_attribute_range(i).decode() for i, k in enumerate(keys)}
    return keys, defaults, ranges


#: Config attribute keys of the plugin, in the order MuJoCo stores them in ``plugin_attr``.
#: DEFAULTS and RANGES come from the compiled plugin itself (one source of truth).
ATTRIBUTES, DEFAULTS, RANGES = _introspect()


@dataclass(frozen=True)
class StateEntry:
    """One entry of a plugin's ``plugin_state`` or ``act`` block.

    Attributes
    ----------
    index : int
        Index into the block (of one plugin instance or actuator).
    name : str
        Its name, e.g. ``"u_raw"`` (thesis names where the thesis has one).
    unit : str
        SI unit, ``"-"`` for a dimensionless value.
    kind : str
        ``"step"``: a value of the current physics step; ``"state"``: an integrated state;
        ``"counter"``: counted since reset.
    meaning : str
    """

    index: int
    name: str
    unit: str
    kind: str
    meaning: str


def _layouts() -> dict[str, tuple[StateEntry, ...]]:
    load()
    lib = _handle
    lib.milsim_layout_count.restype = ctypes.c_int
    lib.milsim_layout_name.restype = ctypes.c_char_p
    lib.milsim_layout_name.argtypes = [ctypes.c_int]
    lib.milsim_layout_size.restype = ctypes.c_int
    lib.milsim_layout_size.argtypes = [ctypes.c_int]
    lib.milsim_layout_index.restype = ctypes.c_int
    lib.milsim_layout_index.argtypes = [ctypes.c_int, ctypes.c_int]
    lib.milsim_layout_field.restype = ctypes.c_char_p
    lib.milsim_layout_field.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p]
    out = {}
    for layout in range(lib.milsim_layout_count()):
        entries = []
        for i in range(lib.milsim_layout_size(layout)):
            fields = {key: lib.milsim_layout_field(layout, i, key.encode()).decode()
                      for key in ("name", "unit", "kind", "meaning")}
            entries.append(StateEntry(lib.milsim_layout_index(layout, i), **fields))
        out[lib.milsim_layout_name(layout).decode()] = tuple(entries)
    return out


#: State layouts of the compiled plugins: ``"<plugin>/<block>"`` -> entries in index order.
#: ``"milsim.hydraulic_valve/plugin_state"``, ``"milsim.hydraulic_valve/act1"`` and ``".../act2"``
#: (the act variables with a first- or second-order spool), ``"milsim.linear_actuator/plugin_state"``.
LAYOUTS = _layouts()


def layout(plugin: str, block: str) -> tuple[StateEntry, ...]:
    """The entries of ``block`` (``"plugin_state"``, ``"act1"``, ``"act2"``) of ``plugin``.

    Raises
    ------
    KeyError
        If the library has no such layout (the message lists those it has).
    """
    key = f"{plugin}/{block}"
    if key not in LAYOUTS:
        raise KeyError(f"no state layout {key!r} in {LIBRARY_NAME} (it has: {', '.join(LAYOUTS)})")
    return LAYOUTS[key]


# The attribute reader shared with the C++ plugin, and the per-simulation parameters (numeric fields
# "<instance>.<key>" the plugin reads at every step): milsim/plugin/parameters.py.
from milsim.plugin.parameters import (  # noqa: E402  (needs the library loaded above)
    BOUNDS, PER_SIMULATION, add_valve_parameters, numeric_name, parameter_address, parse_attribute,
    parse_number, set_valve_parameters, valve_parameters,
)
