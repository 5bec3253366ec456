"""The 3-D viewport (pyvistaqt) and picking and selection in it."""
