"""Dialogs and small widgets: the import dialog, file interchange, persistent settings."""
