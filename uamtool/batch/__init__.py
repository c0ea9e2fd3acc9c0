"""uamtool.batch."""
