"""``python -m flatuav``: the ``flatuav`` command (:func:`flatuav.cli.run`)."""
from .cli import run

run()
