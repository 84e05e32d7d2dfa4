"""The file formats of the identification package, in one place: the
`EXPERIMENTS.toml` reader (`toml`), the CSV records (`csv`) and `fit.json`
(`fit_json`)."""
