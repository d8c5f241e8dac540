"""The `collide` command line (Typer app in `cli.main`)."""
