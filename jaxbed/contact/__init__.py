"""Contact laws (docs/model.md §2–§6): the composed force of a batch of contacts
(`jaxbed.contact.law`), the constants of one contact (`constants`), and its sub-models: the
normal laws (`normal`: Hertz–Tsuji and the linear spring–dashpot; `jkr`), adhesion
(`adhesion`), the tangential spring and Coulomb limit (`tangential`), and the kick window the
swept law averages over (`window`). `ContactModel`, the static choice among them, lives with the
scene's other records in `jaxbed.config`.

The names below are imported when first used, so that a scene's checks, which read the
sub-models' registries, import no JAX.
"""

import importlib as _importlib

_PUBLIC = {"ContactModel": "jaxbed.config", "ContactForces": "jaxbed.contact.law",
           "ContactGeometry": "jaxbed.contact.law", "ContactHistory": "jaxbed.contact.law",
           "make_contact_force": "jaxbed.contact.law", "pair_geometry": "jaxbed.contact.law",
           "plane_geometry": "jaxbed.contact.law", "torques": "jaxbed.contact.law"}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'jaxbed.contact' has no attribute {name!r}")
    value = getattr(_importlib.import_module(_PUBLIC[name]), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted({*_PUBLIC, "adhesion", "constants", "jkr", "law", "normal", "tangential",
                   "vector", "window"})
