"""The experimenter's live study monitor (``evorobogami monitor``): a read-only table over ``study.monitor``."""
