"""The `frictionjax` command line (the only layer that touches files and plots)."""
