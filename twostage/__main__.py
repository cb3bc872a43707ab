"""``python -m twostage``: the command line."""
import sys

from twostage.cli import main

sys.exit(main())
