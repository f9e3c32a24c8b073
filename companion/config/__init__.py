"""The config schema: scenarios and encounter sets (:mod:`scenario`), read from TOML and JSON Lines
into validated typed records that the daemon, the evaluator and the SITL harness share; the field
tables' machinery and :class:`~schema.ConfigError`, which the daemon's vehicle config uses too
(:mod:`schema`)."""
