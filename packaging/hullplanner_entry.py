"""The frozen bundle's entry point: ``hullplanner`` as the console script is.

``multiprocessing.freeze_support()`` must run first: meshing and planning run in
worker processes started with the spawn context, and in a PyInstaller bundle a
spawned worker is this same executable started again with multiprocessing's
arguments; freeze_support() turns that start into the worker and never returns
to the command line parser.
"""

import multiprocessing
import sys

if __name__ == "__main__":
    multiprocessing.freeze_support()
    from hullplanner_app.cli import main

    sys.exit(main())
