"""The example sweep files (YAML/TOML), installed with the package: ``pendular sweep example:NAME``."""
