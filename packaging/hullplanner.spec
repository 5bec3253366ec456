# PyInstaller spec for the HullPlanner desktop bundle (one folder: dist/hullplanner/).
#
# Build it with `make package` (packaging/package.sh), which also runs the bundle's
# --self-test. By hand, from the repository root:
#     pyinstaller --noconfirm --distpath dist --workpath build packaging/hullplanner.spec
#
# What PyInstaller's own hooks and pyinstaller-hooks-contrib already handle: PySide6
# (Qt libraries, the xcb platform plugin, image formats), vtkmodules (one hook per VTK
# module), pyvista (its plotter entry points), numba and llvmlite, scipy, matplotlib
# (its data and a temporary MPLCONFIGDIR at run time). What this spec adds:
# - ompl, open3d and PyMatching have no hooks; their extension modules import their
#   sub-modules from C++, which PyInstaller cannot see, so they are listed by hand.
#   Their shared libraries (libompl, libOpen3D, libtbb, the boost copy in ompl.libs)
#   are found by PyInstaller's binary dependency analysis of those extensions.
# - open3d's optional TensorFlow and PyTorch operator libraries (80 MB) and its GUI
#   resources are left out: HullPlanner uses neither open3d's ML nor its viewer.
# - pyvistaqt reads its own version from its package metadata at import.
# - The sample survey and the icons, which --self-test and the window need; the
#   self-test finds them under sys._MEIPASS.
# - The app's own modules are all collected: the worker processes import the
#   functions they run (core.pipeline, core.planner) by name.

from pathlib import Path

from PyInstaller.utils.hooks import collect_data_files, collect_submodules, copy_metadata

ROOT = Path(SPECPATH).resolve().parent  # noqa: F821 (SPECPATH is set by PyInstaller)

datas = [
    (str(ROOT / "resources" / "sample_survey"), "resources/sample_survey"),
    (str(ROOT / "resources" / "icons"), "resources/icons"),
]
datas += collect_data_files("pyvistaqt")
datas += copy_metadata("pyvistaqt")
datas += copy_metadata("hullplanner")
datas += copy_metadata("fast-tsp")  # its version in the About box

hiddenimports = collect_submodules("hullplanner_app")
hiddenimports += collect_submodules("ompl")
hiddenimports += ["open3d.pybind", "pymatching._cpp_pymatching"]
# real data in (issue 13): rosbags finds its message stores and storage plugins by
# module name, laspy loads its LAZ back end (lazrs) only when a .laz is read
hiddenimports += collect_submodules("rosbags") + ["lazrs", "pye57", "laspy.compression"]
hiddenimports += ["vtkmodules.qt.QVTKRenderWindowInteractor", "vtkmodules.util.numpy_support"]

excludes = [
    # other Qt bindings (qtpy, used by pyvistaqt, must find PySide6 and nothing else)
    "PyQt5", "PyQt6", "PySide2", "tkinter",
    # open3d's optional machine-learning back ends and notebooks (open3d does import
    # plotly and dash for its notebook viewer, so those two stay)
    "torch", "tensorflow", "open3d.ml.tf", "open3d.ml.torch", "open3d._ml3d", "notebook", "jupyterlab", "ipywidgets",
    "IPython", "jedi", "parso",
    # test tools that conftest modules of numpy and scipy mention
    "pytest", "_pytest", "pytestqt", "hypothesis",
    # evaluate --scheduler's cluster client: a command-line option for installs, not the
    # bundle (there it says that it needs dask.distributed); fast-tsp, a plain extension
    # module found by the import analysis, stays in
    "distributed", "dask",
]

a = Analysis(  # noqa: F821
    [str(ROOT / "packaging" / "hullplanner_entry.py")],
    pathex=[str(ROOT)],
    binaries=[],
    datas=datas,
    hiddenimports=hiddenimports,
    hookspath=[],
    runtime_hooks=[],
    excludes=excludes,
    noarchive=False,
)
# open3d's TensorFlow/PyTorch ops are never imported by HullPlanner
a.binaries = [b for b in a.binaries if not Path(b[0]).name.startswith(("open3d_tf_ops", "open3d_torch_ops"))]

pyz = PYZ(a.pure)  # noqa: F821

exe = EXE(  # noqa: F821
    pyz,
    a.scripts,
    [],
    exclude_binaries=True,
    name="hullplanner",
    debug=False,
    strip=False,
    upx=False,
    console=True,  # the CLI commands print to the terminal; the GUI opens its own window
)

coll = COLLECT(  # noqa: F821
    exe,
    a.binaries,
    a.datas,
    strip=False,
    upx=False,
    name="hullplanner",
)
