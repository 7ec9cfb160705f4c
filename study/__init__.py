"""study: the study config, protocol state machine, crash-safe capture log, export and replay scripts (no UI)."""
