"""Default controller gains (TOML) shipped with :mod:`flatuav.hil`."""

__all__: list[str] = []
