"""flatuav: the umbrella package. It owns only the console entry point and the shared error type.

The work lives in the sibling packages ``planning``, ``hil``, ``firmware_bridge``, ``logs`` and
``analysis``; each registers its own subcommands (see :mod:`flatuav.cli`).
"""

from .errors import InputError

__all__ = ["InputError"]
__version__ = "0.1.0"
