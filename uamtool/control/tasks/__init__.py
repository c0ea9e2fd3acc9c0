"""uamtool.control.tasks."""
