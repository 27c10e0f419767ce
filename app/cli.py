"""`python -m app.cli` and `app.cli:main` keep working for scripts written before app/commands/."""
import sys

from app.commands.cli import build_parser, main  # noqa: F401

if __name__ == "__main__":
    sys.exit(main())
