"""The commands this package adds to `frictionjax` (`synth`, `fit`), found
through the `frictionjax.commands` entry-point group."""
