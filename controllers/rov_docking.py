"""Old name of the ROV controller process, kept because scenarios and users name it:
``python -m controllers.rov_docking ...`` runs ``python -m controllers.rov ...``."""

import sys

from controllers.common.status import SOLVED
from controllers.common.status import rov_code as status_code
from controllers.rov.__main__ import (
    START_WARN_M,
    STARTS,
    STATE,
    THRUSTERS,
    DockingController,
    main,
)

__all__ = [
    "SOLVED", "START_WARN_M", "STARTS", "STATE", "THRUSTERS", "DockingController", "main",
    "status_code",
]

if __name__ == "__main__":
    sys.exit(main())
