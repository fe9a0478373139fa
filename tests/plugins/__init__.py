"""Extension modules of the test suite: each adds ONE thing (a check, ...) in one file."""
