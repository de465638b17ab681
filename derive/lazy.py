"""Package-level exports imported on first use, so that importing a package stays cheap.

Each package of flywheel-bike exports its public functions and records at package level
(``derive.load_parameters``, ``synth.synthesize``, ``validate.validate_controller``...);
importing them all would load sympy, CasADi, python-control, cvxpy and the rest on
``import synth``.  :func:`lazy_exports` gives a package the module-level ``__getattr__``
and ``__dir__`` of PEP 562 over a table ``module -> names``: a name is imported from its
module when first asked for, then cached in the package.  This module imports nothing
but the standard library.

References
----------
PEP 562, "Module __getattr__ and __dir__", https://peps.python.org/pep-0562/
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["lazy_exports"]


def lazy_exports(package, table):
    """``__getattr__, __dir__, __all__ = lazy_exports(__name__, {"pkg.mod": ("f", "Rec"), ...})``.

    Parameters
    ----------
    package : str
        The package's ``__name__`` (the package module must be importing itself).
    table : dict
        Module name -> the public names it defines.

    Returns
    -------
    __getattr__, __dir__ : function
        For the package's namespace; an unknown name raises ``AttributeError``
        ("module 'pkg' has no attribute 'x'").
    __all__ : list of str
        Every exported name, sorted.
    """
    where = {}
    for module, names in table.items():
        for name in names:
            if name in where:
                raise ValueError(f"{package}: {name!r} exported by both {where[name]} and {module}")
            where[name] = module
    namespace = sys.modules[package].__dict__

    def __getattr__(name):
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(where))

    return __getattr__, __dir__, sorted(where)
