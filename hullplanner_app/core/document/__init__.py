"""The project document: one file with the survey, the edits, the labels and every result;
the workflow states of its steps; autosave; opening whatever file the operator hands us;
and the one module (results.py) that names, reads and writes every result key.
Imports core.base, core.io and core.survey."""
