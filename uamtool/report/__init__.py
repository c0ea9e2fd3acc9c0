"""uamtool.report."""
