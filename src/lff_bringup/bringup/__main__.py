"""``python -m lff_bringup.bringup``: the same as ``lff-bringup``."""

from lff_bringup.bringup.cli import cli

if __name__ == "__main__":
    cli()
