"""Old name of the hovercraft controller process, kept because scenarios and users name it:
``python -m controllers.hovercraft_nmpc ...`` runs ``python -m controllers.hovercraft ...``."""

import sys

from controllers.common.status import SOLVED
from controllers.hovercraft.__main__ import STATE, main, parse_reference

__all__ = ["SOLVED", "STATE", "main", "parse_reference"]

if __name__ == "__main__":
    sys.exit(main())
