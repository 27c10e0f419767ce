"""`python -m app ARGS` is `shatterbox ARGS`."""
import sys

from app.commands.cli import main

sys.exit(main())
