"""uamtool.viz."""
