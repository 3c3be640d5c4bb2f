"""Default vehicle parameters (TOML) shipped with :mod:`flatuav.planning`."""

__all__: list[str] = []
