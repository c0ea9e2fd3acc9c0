"""uamtool.record."""
