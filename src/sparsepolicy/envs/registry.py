"""The one registry of PDEs: names, factories and gymnasium ids.

Everything that needs a PDE by name (the gymnasium ids, :func:`make_vec`, the CLI's ``--env``,
the training presets, the evaluation sets, figures, the report and the sweep) looks it up here,
once, and passes the :class:`PDEEntry` on. The built-in PDEs register through the same call a
user makes::

    import sparsepolicy

    sparsepolicy.register_pde("mypde", MyPDE, presets={"default": {"episodes": 100}})

A PDE is also found without registering it:

- by an import path ``"package.module:Factory"`` (the current directory is importable while
  the module is imported, so ``--env mypde:MyPDE`` finds ``./mypde.py``); the module may call
  :func:`register_pde` for that name itself, otherwise the factory is registered as it is;
- through the entry-point group ``sparsepolicy.pdes`` of an installed package (name = the
  entry point's name, value = the factory).

The registry holds a PDE's own training presets and ``"auto"`` values as plain data, as given;
the experiments merge their generic defaults under them and validate them
(:mod:`sparsepolicy.experiments.presets`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import importlib
import importlib.metadata
import re
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Any

import gymnasium as gym

from sparsepolicy._imports import import_root
from sparsepolicy.envs.errors import PDEDefinitionError
from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.task import ExternalTask

__all__ = [
    "ENTRY_POINT_GROUP",
    "PDEEntry",
    "ensure_registered",
    "entry_for_id",
    "is_registered",
    "pde_entry",
    "register_pde",
    "register_resolver",
    "registered_pdes",
]

#: The entry-point group an installed package declares its PDEs in.
ENTRY_POINT_GROUP = "sparsepolicy.pdes"

_NAME = re.compile(r"^[A-Za-z_][\w.-]*(:[A-Za-z_]\w*)?$")

#: A saved model's file, a name too (``runs/x/model.json``): what a resolver registers.
_FILE_NAME = re.compile(r"^\S+\.json$")

#: Who registers names nothing else knows (:func:`register_resolver`).
_RESOLVERS: list[Callable[[str], Any]] = []


@dataclass(frozen=True)
class PDEEntry:
    """A registered PDE or external task: how to build it and how the pipeline runs it.

    Attributes:
        name: What configs, run directories and ``--env`` call it (``"ks"``, ``"mypde:MyPDE"``).
        factory: Builds the PDE (a :class:`ParametricPDE` subclass or any callable returning one);
            keyword arguments are PDE options. Or builds an :class:`ExternalTask` (a gymnasium
            env made parametric: :mod:`sparsepolicy.envs.task`).
        env_id: Its gymnasium id (``sparsepolicy/<Factory>-v0`` unless given).
        presets: The PDE's own training presets, preset name -> ``TrainConfig`` fields (the
            experiments merge them over their generic ones: ``experiments.presets``).
        auto: The PDE's own meaning of ``"auto"`` config values (``time_limit``,
            ``prune_selection``, ``reproduce_prune_terms``, ``local_window``), over the
            experiments' generic ones.
        origin: The directory a ``module:Factory`` entry's module was imported from (``None``
            for an entry registered by a call): a sweep's worker imports it from there too.
    """

    name: str
    factory: Callable[..., ParametricPDE | ExternalTask]
    env_id: str
    presets: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    auto: Mapping[str, Any] = field(default_factory=dict)
    origin: str | None = None

    def make(self, **options: Any) -> ParametricPDE | ExternalTask:
        """A new PDE instance with ``options`` (e.g. ``initial_condition="random"`` for KS), or
        the task."""
        try:
            pde = self.factory(**options)
        except Exception as err:  # the user's code: its failure is the message, not a traceback
            raise PDEDefinitionError(
                f"PDE {self.name!r} cannot be built: {_factory_name(self.factory)} raised "
                f"{type(err).__name__}: {err}"
            ) from err
        if not isinstance(pde, ParametricPDE | ExternalTask):
            raise PDEDefinitionError(
                f"PDE {self.name!r}: {_factory_name(self.factory)} returned "
                f"{type(pde).__name__}, not a ParametricPDE or an ExternalTask"
            )
        return pde

    @property
    def episode_steps(self) -> int:
        """Control steps of an episode: the PDE's time line's, or the task's."""
        problem = self.pde
        if isinstance(problem, ExternalTask):
            return problem.max_episode_steps
        return problem.timeline.n_control_steps

    @property
    def is_task(self) -> bool:
        """Whether this is an external task (a gymnasium env the product can only step)."""
        return isinstance(self.pde, ExternalTask)

    def registration(self) -> dict[str, Any]:
        """What :func:`ensure_registered` needs to rebuild this entry in another process (a
        sweep worker): picklable when the factory is importable (defined at a module's top
        level); for a ``module:Factory`` entry, where its module is imported from."""
        if self.origin is not None:  # the factory unpickles only once its module is importable
            return {"origin": self.origin}
        return {
            "factory": self.factory,
            "presets": {name: dict(fields) for name, fields in self.presets.items()},
            "auto": dict(self.auto),
            "env_id": self.env_id,
        }

    @cached_property
    def pde(self) -> ParametricPDE | ExternalTask:
        """The PDE with default options, or the task (built once; read its parameters,
        layout, sensors and actuators)."""
        return self.make()


def _factory_name(factory: Callable[..., Any]) -> str:
    """How a message names a factory: ``module.Qualname()``."""
    source = factory.func if isinstance(factory, functools.partial) else factory
    name = getattr(source, "__qualname__", type(source).__name__)
    return f"{getattr(source, '__module__', '?')}.{name}()"


_REGISTRY: dict[str, PDEEntry] = {}
_entry_points_loaded = False


def _given(task: ExternalTask) -> ExternalTask:
    """The factory of a task registered as an instance (picklable with it)."""
    return task


def register_pde(
    name: str,
    factory: Callable[..., ParametricPDE | ExternalTask] | ExternalTask,
    *,
    presets: Mapping[str, Mapping[str, Any]] | None = None,
    auto: Mapping[str, Any] | None = None,
    env_id: str | None = None,
    replace: bool = False,
) -> PDEEntry:
    """Register a PDE under ``name`` and its gymnasium id (with a batched vector entry point).

    Args:
        name: Letters, digits, ``_ . -``, optionally ``module:Factory``, or the path of a
            saved model's ``*.json`` (with ``env_id``); not yet registered (unless
            ``replace``).
        factory: A :class:`ParametricPDE` subclass or a callable returning one. Its class
            attributes ``presets`` and ``auto``, if any, are used where the arguments are
            ``None``. Or an :class:`ExternalTask` (or a callable returning one), whose own
            ``presets`` and ``auto`` are used where the arguments are ``None``.
        presets: Preset name -> ``TrainConfig`` fields, merged over the experiments' generic
            presets (:data:`sparsepolicy.experiments.presets.GENERIC_PRESETS`).
        auto: What this PDE's ``"auto"`` config values mean, over the experiments' generic
            ones (:data:`sparsepolicy.experiments.presets.GENERIC_AUTO`, whose keys it may set).
        env_id: Gymnasium id (default ``sparsepolicy/<factory name>-v0``).
        replace: Replace an entry of the same name (and its gymnasium id).

    Returns:
        The entry.

    Raises:
        ValueError: A bad or taken name or id, presets that are not mappings of field names,
            or ``auto`` that is not a mapping.
    """
    if not isinstance(name, str) or not (_NAME.match(name) or _FILE_NAME.match(name)):
        raise ValueError(
            f"PDE name must be letters, digits, '_', '.', '-' (optionally 'module:Factory'), "
            f"or a model file's path (*.json); got {name!r}"
        )
    if isinstance(factory, ExternalTask):
        factory = functools.partial(_given, factory)
    if not callable(factory):
        raise ValueError(f"PDE {name!r}: factory must be callable, got {type(factory).__name__}")
    if name in _REGISTRY and not replace:
        raise ValueError(f"a PDE named {name!r} is registered already (pass replace=True)")
    # a class, or a functools.partial of one (KS on a larger domain): the class's data
    source = factory.func if isinstance(factory, functools.partial) else factory
    presets = getattr(source, "presets", None) if presets is None else presets
    auto = getattr(source, "auto", None) if auto is None else auto
    for preset, fields in (presets or {}).items():
        if not isinstance(preset, str) or not isinstance(fields, Mapping):
            raise ValueError(
                f"PDE {name!r}: presets must map preset names to mappings of config fields; "
                f"got {preset!r}: {fields!r}"
            )
    if not isinstance(auto or {}, Mapping):
        raise ValueError(f"PDE {name!r}: auto must be a mapping; got {auto!r}")
    if env_id is None:
        env_id = f"sparsepolicy/{getattr(factory, '__name__', name.replace(':', '.'))}-v0"
    for other in _REGISTRY.values():
        if other.env_id == env_id and other.name != name:
            raise ValueError(
                f"PDE {name!r}: gymnasium id {env_id!r} belongs to PDE {other.name!r}; pass env_id="
            )
    entry = PDEEntry(
        name=name,
        factory=factory,
        env_id=env_id,
        presets=MappingProxyType(
            {k: MappingProxyType(dict(v)) for k, v in (presets or {}).items()}
        ),
        auto=MappingProxyType(dict(auto or {})),
    )
    problem = entry.pde  # builds the PDE (or the task): a failing one is not registered
    if isinstance(problem, ExternalTask):
        entry = dataclasses.replace(
            entry,
            presets=entry.presets
            or MappingProxyType({k: MappingProxyType(dict(v)) for k, v in problem.presets.items()}),
            auto=entry.auto or MappingProxyType(dict(problem.auto)),
        )
        entry.__dict__["pde"] = problem  # the cached property, kept: a task is immutable
        steps = problem.max_episode_steps
        single, vector, argument = "task:TaskEnv", "task_vector:TaskVectorEnv", "task"
    else:
        steps = problem.timeline.n_control_steps
        single, vector, argument = "env:ParametricPDEEnv", "vector:ParametricPDEVectorEnv", "pde"
    _REGISTRY[name] = entry
    if env_id in gym.registry:
        del gym.registry[env_id]
    gym.register(
        id=env_id,
        entry_point=f"sparsepolicy.envs.{single}",
        vector_entry_point=f"sparsepolicy.envs.{vector}",
        max_episode_steps=steps,
        kwargs={argument: name},
    )
    return entry


def is_registered(name: str) -> bool:
    """Whether ``name`` is registered (without importing anything)."""
    return name in _REGISTRY


def ensure_registered(name: str, registration: Mapping[str, Any]) -> None:
    """Register ``name`` from ``PDEEntry.registration()`` unless it is registered already: a
    spawned sweep worker knows the PDEs its parent registered or imported at run time."""
    if name in _REGISTRY:
        return
    if "origin" in registration:
        _import_pde(name, registration["origin"])
    else:
        register_pde(name, **registration)


def registered_pdes() -> tuple[str, ...]:
    """The names registered so far (built-in, user-registered and installed), sorted."""
    _load_entry_points()
    return tuple(sorted(_REGISTRY))


def register_resolver(resolver: Callable[[str], PDEEntry | None]) -> None:
    """Let ``resolver`` register names that no entry, entry point or import path is: it
    returns the entry it registered for the name, or ``None`` (not its kind of name). The
    experiments register one for a saved model's file (``--env runs/x/model.json``), which
    layers above the environments cannot be imported from here. Registering it twice is
    once."""
    if resolver not in _RESOLVERS:
        _RESOLVERS.append(resolver)


def pde_entry(name: str) -> PDEEntry:
    """The entry of ``name``: registered, installed (entry point), found by a resolver (a
    saved model's file) or ``module:Factory``.

    Raises:
        ValueError: No such PDE, naming the registered ones; or the import path fails (with
            the import error).
    """
    if name in _REGISTRY:
        return _REGISTRY[name]
    _load_entry_points()
    if name in _REGISTRY:
        return _REGISTRY[name]
    for resolve in _RESOLVERS:
        entry = resolve(name)
        if entry is not None:
            return entry
    if isinstance(name, str) and ":" in name and _NAME.match(name):
        return _import_pde(name, str(Path.cwd()))
    raise ValueError(
        f"no PDE named {name!r}; registered: {list(registered_pdes())} (or give "
        "'module:Factory' for a PDE in your own module, or a saved model's model.json)"
    )


def _import_pde(name: str, directory: str) -> PDEEntry:
    """Import the module of ``name`` (``module:Factory``) with ``directory`` importable and
    register its factory, unless the module registered ``name`` itself.

    A console script's ``sys.path`` lacks the working directory, where ``--env mypde:MyPDE``
    finds ``./mypde.py``: ``directory`` is put on it for the import and the registration only
    (which builds the PDE once), so a PDE's module imports what it needs by then. The entry
    remembers the directory the module came from (``PDEEntry.origin``: ``directory``, or an
    entry of the caller's ``sys.path``) for a sweep's workers, which import it from there.
    """
    module_name, attribute = name.split(":")
    with _importable(directory):
        try:
            module = importlib.import_module(module_name)
        except Exception as err:  # ImportError, or the module's own code failing
            raise PDEDefinitionError(
                f"PDE {name!r}: cannot import {module_name!r} ({type(err).__name__}: {err})"
            ) from err
        if name not in _REGISTRY:
            factory = getattr(module, attribute, None)
            if factory is None:
                raise ValueError(f"PDE {name!r}: module {module_name!r} has no {attribute!r}")
            register_pde(name, factory)
    # where it was found: `directory`, or the caller's own sys.path (a sweep's Ray workers
    # do not inherit that)
    origin = import_root(module_name) or directory
    entry = _REGISTRY[name] = dataclasses.replace(_REGISTRY[name], origin=origin)
    return entry


@contextlib.contextmanager
def _importable(directory: str) -> Iterator[None]:
    """``directory`` on ``sys.path`` inside the block, last (it shadows no installed module)."""
    added = directory not in sys.path
    if added:
        sys.path.append(directory)
    try:
        yield
    finally:
        if added:
            sys.path.remove(directory)


def entry_for_id(env_id: str) -> PDEEntry:
    """The entry registered under the gymnasium id ``env_id``.

    Raises:
        ValueError: No PDE has that id (naming the registered ids).
    """
    _load_entry_points()
    for entry in _REGISTRY.values():
        if entry.env_id == env_id:
            return entry
    ids = sorted(entry.env_id for entry in _REGISTRY.values())
    raise ValueError(f"env_id must be one of {ids}; got {env_id!r}")


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if point.name in _REGISTRY:
            continue
        try:
            register_pde(point.name, point.load())
        except Exception as err:  # another package's PDE must not break this one
            warnings.warn(
                f"sparsepolicy: PDE entry point {point.name!r} ({point.value}) could not be "
                f"registered: {type(err).__name__}: {err}",
                stacklevel=2,
            )
