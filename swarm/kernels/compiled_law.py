"""companion.law compiled with numba: the same functions, not a copy of them.

Each plain function of companion.law is rebuilt from its own code object over a copy of
the module's globals in which every one of those functions (and each plain function the
law imports, messages.frames.wrap_pi) is replaced by its compiled twin, then handed to
numba. A compiled function calling ``norm3`` therefore calls the
compiled ``norm3``, and nothing of the law is written twice; the companion keeps no
numba. tests/test_compiled_law.py checks the compiled calls against the plain ones bit
for bit, on hand-made, degenerate and random geometry.

Use: ``from swarm.kernels.compiled_law import law`` and call ``law.command(...)`` from
Python or from another numba function (a module-like namespace numba resolves at compile
time).
"""
from __future__ import annotations

import types

from numba import njit

from companion import law as _plain


def _compiled(module: types.ModuleType) -> types.ModuleType:
    out = types.ModuleType(f"{__name__}.{module.__name__.rsplit('.', 1)[-1]}",
                           f"{module.__name__}, compiled by {__name__}")
    ns = dict(vars(module))
    plain = {name: f for name, f in vars(module).items()
             if isinstance(f, types.FunctionType) and f.__module__ == module.__name__}
    for name, f in plain.items():
        rebuilt = types.FunctionType(f.__code__, ns, name, f.__defaults__, f.__closure__)
        rebuilt.__qualname__ = f.__qualname__
        rebuilt.__doc__ = f.__doc__
        ns[name] = njit(cache=True)(rebuilt)        # bound before any is compiled: lazily
        setattr(out, name, ns[name])
    for name, value in vars(module).items():
        if name in plain or name.startswith("__"):
            continue
        if isinstance(value, types.FunctionType):
            # A plain function the law imports (messages.frames.wrap_pi): compiled over
            # its own module's globals, so it must call nothing plain itself.
            value = ns[name] = njit(cache=True)(value)
        setattr(out, name, value)
    return out


law = _compiled(_plain)
