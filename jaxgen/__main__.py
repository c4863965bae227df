"""``python -m jaxgen``: the command-line interface (see ``jaxgen.cli``)."""

from jaxgen.cli import entry

if __name__ == "__main__":
    entry()
