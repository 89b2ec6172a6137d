"""Every public callable documents each of its parameters (python-control's rule, numpydoc style).

The public surface is the ``__all__`` of :mod:`hybridtraj` and of its public subpackages and modules, and
the public methods of the public classes (those defined in hybridtraj, not inherited from torch or
object). A callable's docstring must have a ``Parameters`` (or ``Other Parameters``) section that names
each parameter of its signature but ``self``, ``cls``, ``*args`` and ``**kwargs``, and names no parameter
it does not have. A class is checked with its ``__init__``'s docstring added to its own; a dataclass may
document its fields under ``Attributes`` instead, and must document each of them (``init=False`` ones too).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re
from collections.abc import Callable, Iterator

import pytest

MODULES = (
    "hybridtraj",
    "hybridtraj.estimators",
    "hybridtraj.baselines",
    "hybridtraj.physics",
    "hybridtraj.learned",
    "hybridtraj.io",
    "hybridtraj.evaluation",
    "hybridtraj.metrics",
)

#: Sections whose entries name parameters, and the one that may name a dataclass's fields.
PARAM_SECTIONS = ("Parameters", "Other Parameters")
ATTR_SECTION = "Attributes"


def _sections(doc: str | None) -> dict[str, list[str]]:
    """The numpydoc sections of a docstring: heading -> its lines (a heading is underlined by dashes)."""
    lines = inspect.cleandoc(doc or "").splitlines()
    out: dict[str, list[str]] = {}
    current: list[str] | None = None
    i = 0
    while i < len(lines):
        line = lines[i]
        if (
            i + 1 < len(lines)
            and line.strip()
            and not line[0].isspace()
            and re.fullmatch(r"-{3,}", lines[i + 1].strip())
        ):
            current = out.setdefault(line.strip(), [])
            i += 2
            continue
        if current is not None:
            current.append(line)
        i += 1
    return out


def _entries(lines: list[str]) -> list[str]:
    """The names an entry list documents: each unindented line is ``name[, name...] [: type]``. A prose
    line at that indentation is an entry to numpydoc too, and comes back here as a name that is no
    parameter's."""
    names = []
    for line in lines:
        if not line.strip() or line[0].isspace():
            continue
        head = line.split(" : ", 1)[0].strip()
        names.extend(n.strip().lstrip("*") for n in head.split(",") if n.strip())
    return names


def _signature_names(obj: Callable[..., object]) -> list[str]:
    sig = inspect.signature(obj)
    skip = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return [p.name for p in sig.parameters.values() if p.name not in ("self", "cls") and p.kind not in skip]


def _problems(qualname: str, obj: Callable[..., object], doc: str | None, fields: list[str] | None) -> list[str]:
    """What is wrong with ``obj``'s documentation of its parameters (``fields``: a dataclass's fields)."""
    sections = _sections(doc)
    documented = [n for s in PARAM_SECTIONS for n in _entries(sections.get(s, []))]
    attributes = _entries(sections.get(ATTR_SECTION, [])) if fields is not None else []
    wanted = _signature_names(obj)
    if fields is not None:
        wanted += [f for f in fields if f not in wanted]
    out = []
    missing = [n for n in wanted if n not in documented and n not in attributes]
    if missing:
        out.append(f"{qualname}: undocumented parameters {missing}")
    extra = [n for n in documented if n not in wanted]
    if fields is not None:  # a dataclass's Attributes may add properties, but no name it lacks
        extra += [n for n in attributes if n not in wanted and not hasattr(obj, n)]
    if extra:
        out.append(f"{qualname}: documents parameters it does not have {extra}")
    return out


def _public_surface() -> Iterator[tuple[str, Callable[..., object], str | None, list[str] | None]]:
    """(qualified name, callable, docstring, dataclass fields or None) for every public callable, once."""
    seen: set[int] = set()
    for mod_name in MODULES:
        module = importlib.import_module(mod_name)
        for name in module.__all__:
            obj = getattr(module, name)
            if id(obj) in seen or not callable(obj):
                continue
            seen.add(id(obj))
            qual = f"{mod_name}.{name}"
            if not inspect.isclass(obj):
                yield qual, obj, obj.__doc__, None
                continue
            if issubclass(obj, BaseException):
                continue
            doc = obj.__doc__ or ""
            init = obj.__dict__.get("__init__")
            if init is not None and init.__doc__ and not dataclasses.is_dataclass(obj):
                doc += "\n" + inspect.cleandoc(init.__doc__)
            fields = [f.name for f in dataclasses.fields(obj)] if dataclasses.is_dataclass(obj) else None
            yield qual, obj, doc, fields
            for klass in obj.__mro__:
                if not klass.__module__.startswith("hybridtraj"):
                    continue
                for attr, value in vars(klass).items():
                    if attr.startswith("_"):
                        continue
                    func = value.__func__ if isinstance(value, (classmethod, staticmethod)) else value
                    if inspect.isfunction(func) and id(func) not in seen:
                        seen.add(id(func))
                        yield f"{qual}.{attr}", func, func.__doc__, None


@pytest.fixture(scope="module")
def surface() -> list[tuple[str, Callable[..., object], str | None, list[str] | None]]:
    return list(_public_surface())


def test_surface_is_walked(surface) -> None:
    """The walk reaches the names the rule is about (a broken walk would pass everything)."""
    names = {q for q, *_ in surface}
    for q in (
        "hybridtraj.Predictor",
        "hybridtraj.Predictor.load",
        "hybridtraj.Predictor.update",
        "hybridtraj.Predictor.forecast",
        "hybridtraj.estimators.KalmanFrontEnd.noise_variance",
        "hybridtraj.baselines.KinematicForecaster.predict",
        "hybridtraj.learned.ModelConfig",
        "hybridtraj.learned.TrainConfig",
        "hybridtraj.learned.LearnedForecaster.predict",
        "hybridtraj.io.read_csv",
        "hybridtraj.evaluation.evaluate",
        "hybridtraj.evaluation.Evaluation",
        "hybridtraj.evaluation.MethodScore",
        "hybridtraj.metrics.rmse",
    ):
        assert q in names, q
    assert len(surface) > 100


def test_every_parameter_is_documented(surface) -> None:
    problems = [p for q, obj, doc, fields in surface for p in _problems(q, obj, doc, fields)]
    assert not problems, "\n".join(problems)


def test_every_public_callable_has_a_docstring(surface) -> None:
    bare = [q for q, _, doc, _ in surface if not (doc or "").strip()]
    assert not bare, bare


def test_checker_catches_the_faults() -> None:
    """The parser finds an undocumented parameter, a stale one, and prose at the entries' indentation."""

    def f(a: int, b: int, *args: int, c: int = 0, **kw: int) -> None:
        """Summary.

        Parameters
        ----------
        a : int
            The first.
        d : int
            Not a parameter.
        A sentence that numpydoc reads as an entry.

        Returns
        -------
        b : int
            A return value, not a parameter's entry.
        """

    problems = _problems("f", f, f.__doc__, None)
    assert problems == [
        "f: undocumented parameters ['b', 'c']",
        "f: documents parameters it does not have ['d', 'A sentence that numpydoc reads as an entry.']",
    ]

    @dataclasses.dataclass
    class D:
        """Summary.

        Attributes
        ----------
        x : float
            A field.
        y : float
            Not one.
        """

        x: float
        z: float = dataclasses.field(default=0.0, init=False)

    assert _problems("D", D, D.__doc__, [f.name for f in dataclasses.fields(D)]) == [
        "D: undocumented parameters ['z']",
        "D: documents parameters it does not have ['y']",
    ]
