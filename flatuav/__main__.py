from flatuav.cli import run

run()
