"""The built-in parameter studies of the paper (TOML files; docs/studies.md, `jaxbed studies`)."""
