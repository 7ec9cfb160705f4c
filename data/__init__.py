"""Package data, no code: environments, the neutral and tutorial designs, the
default study and experiment configs, the synthetic dataset and replay scripts.

Installed as ``evorobogami.data``; read it through ``evorobogami.data_file``.
"""
