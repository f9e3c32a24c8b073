"""The file formats people write and read: scenarios and encounter sets (:mod:`scenario`), read from
TOML and JSON Lines into validated typed records that the daemon, the evaluator and the SITL harness
share; the field tables' machinery and :class:`~schema.ConfigError`, which the daemon's vehicle
config uses too (:mod:`schema`); and ground-truth trace CSVs (:mod:`traces`), written by the
simulator, the evaluator and the SITL harness alike."""
