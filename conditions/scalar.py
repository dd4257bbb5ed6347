"""The physics as plain scalar functions: the `@scalar` marker and binding their constants by name.

Each plant part and each law's torque is one plain function of floats and flags, written once:
the classes call it in Python (the real-time loop's path), and `conditions/kernel.py` compiles the
very same function with numba for the fast simulation. `@scalar(inputs=n)` marks such a function
(its first n arguments change every tick, its constants of a run follow them) so that the kernel
also compiles the scalar functions it calls; `constants(fn, *sources)` reads those constants from
the parameter dataclasses by the function's argument names, so no caller passes them by position,
and `bind(fn, *sources)` is fn with them filled in (what the classes call every tick). The inputs
come first so that the bound function can be fn's own code with the constants as its default
values: calling it costs what a direct call costs (a `functools.partial` costs an extra C-level trip per call,
several times per simulated tick).
"""

from __future__ import annotations

import functools
import inspect
import types
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from conditions.errors import ParameterError

F = TypeVar("F", bound=Callable[..., Any])


def scalar(*, inputs: int) -> Callable[[F], F]:
    """Mark a plain function as physics the kernel compiles; its first `inputs` arguments vary per tick."""

    def mark(fn: F) -> F:
        fn.__scalar_inputs__ = inputs  # type: ignore[attr-defined]
        return fn

    return mark


def is_scalar(obj: Any) -> bool:
    """Whether obj is a function marked with @scalar."""
    return hasattr(obj, "__scalar_inputs__")


@functools.cache
def constant_names(fn: Callable[..., Any]) -> tuple[str, ...]:
    """The names of fn's constant arguments (those after its per-tick inputs)."""
    return tuple(inspect.signature(fn).parameters)[fn.__scalar_inputs__:]  # type: ignore[attr-defined]


def constants(fn: Callable[..., Any], *sources: Any) -> tuple[Any, ...]:
    """fn's constant arguments, each read by its name from the first source that has it.

    A source is a mapping (looked up by key) or any object (an attribute or property, e.g. a
    parameter dataclass). ParameterError names the argument none of them has.
    """
    values = []
    for name in constant_names(fn):
        for source in sources:
            if isinstance(source, Mapping):
                if name in source:
                    values.append(source[name])
                    break
            elif hasattr(source, name):
                values.append(getattr(source, name))
                break
        else:
            raise ParameterError(f"{fn.__name__} needs a constant {name!r} that none of its parameter sets has")
    return tuple(values)


def bind(fn: Callable[..., Any], *sources: Any) -> Callable[..., Any]:
    """fn with its constants from `sources` filled in: a callable of its per-tick inputs only."""
    return with_constants(fn, constants(fn, *sources))


def with_constants(fn: Callable[..., Any], values: tuple[Any, ...]) -> Callable[..., Any]:
    """fn with `values` (its constants, in the order of `constant_names(fn)`) as their default values.

    A plain function sharing fn's code: CPython calls it as fast as fn itself. It must be called
    with all of fn's per-tick inputs, positionally (the classes' hot paths do exactly that).
    """
    names = constant_names(fn)
    if len(values) != len(names) or fn.__defaults__ or fn.__kwdefaults__:
        raise ParameterError(f"{fn.__name__} takes {len(names)} constants without defaults, got {len(values)}")
    bound = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__, tuple(values), fn.__closure__)
    bound.__qualname__, bound.__doc__ = fn.__qualname__, fn.__doc__
    return bound
