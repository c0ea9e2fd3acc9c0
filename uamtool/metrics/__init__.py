"""uamtool.metrics."""
