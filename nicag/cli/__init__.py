"""The `nicag` command line."""
