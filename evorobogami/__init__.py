"""evorobogami: the one console entry point; each subcommand lives in its package's cli module."""
