"""The hobsync test suite."""
