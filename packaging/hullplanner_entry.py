"""The frozen bundle's entry point: ``hullplanner`` as the console script is.

``multiprocessing.freeze_support()`` must run first: meshing and planning run in
worker processes started with the spawn context, and in a PyInstaller bundle a
spawned worker is this same executable started again with multiprocessing's
arguments; freeze_support() turns that start into the worker and never returns
to the command line parser.
"""

import multiprocessing
import os
import sys


def _share_matplotlib_config_dir() -> None:
    """Worker processes use their parent's matplotlib folder.

    PyInstaller's matplotlib run-time hook gives every process of the bundle a new
    temporary MPLCONFIGDIR and removes it when the process exits. A worker that is
    terminated (Cancel, or once it has sent its result) never gets that far, so each
    job would leave an empty folder in the temp folder: remove the worker's at once
    and point it at the parent's, which the parent removes at its exit.
    """
    own = os.environ.get("MPLCONFIGDIR")
    parent = os.environ.get("HULLPLANNER_MPLCONFIGDIR")
    if "--multiprocessing-fork" in sys.argv and parent and own and own != parent:
        try:
            os.rmdir(own)
        except OSError:
            pass
        os.environ["MPLCONFIGDIR"] = parent
    elif own:
        os.environ["HULLPLANNER_MPLCONFIGDIR"] = own


if __name__ == "__main__":
    _share_matplotlib_config_dir()
    multiprocessing.freeze_support()
    from hullplanner_app.cli import main

    sys.exit(main())
