"""One panel per workflow step, each on its job base (ui.jobs)."""
