"""identification: fit friction parameters to measured or synthetic records."""

import frictionjax as _frictionjax  # noqa: F401  (turns on float64)
