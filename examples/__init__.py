"""The example task specs shipped with flatuav (frame: PX4 local NED), found by name from any folder."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["EXAMPLE_NAMES", "example_path"]

#: The shipped task specs, without their ``.toml`` suffix.
EXAMPLE_NAMES: tuple[str, ...] = ("paper_grasp", "obstacle_grasp")


def example_path(name: str) -> Path:
    """Path of the shipped example task spec ``name`` (e.g. ``"paper_grasp"``).

    Raises
    ------
    flatuav.errors.InputError
        When ``name`` is not one of :data:`EXAMPLE_NAMES`.
    """
    from flatuav.errors import InputError

    stem = name.removesuffix(".toml")
    if stem not in EXAMPLE_NAMES:
        raise InputError(f"unknown example {name!r}: choose one of {', '.join(EXAMPLE_NAMES)}")
    return Path(str(resources.files(__package__).joinpath(f"{stem}.toml")))
