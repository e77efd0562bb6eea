"""Sessions: what runs a JISA session or an experiment around the core — the launcher
and its process helpers, lockstep, the in-process runner, the named scenarios (their
plan types in the leaf `plan`), the in-process harnesses, the SLAM experiment harness,
`replay --publish` and the bus benchmark. May import the core, the recorder and the
viewer; only the entrypoints (`coordinator.cli`) import it."""
