"""Sub-commands of the ``gcs`` CLI; each module has ``register(subparsers)``."""
