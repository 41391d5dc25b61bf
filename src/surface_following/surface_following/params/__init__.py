"""Parameters: declaration, the one merge of YAML and overrides, the core's configs, preflight."""
