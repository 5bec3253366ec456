"""The desktop GUI: PySide6 + pyvistaqt. Only this package imports Qt."""
