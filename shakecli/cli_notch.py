"""`shakecli notch ...` sub-commands (placeholder until the notch module lands)."""
import typer

notch_app = typer.Typer(no_args_is_help=True)
