"""python -m cannula_cli: the cannula command."""

from .cli.app import main

if __name__ == "__main__":
    main()
