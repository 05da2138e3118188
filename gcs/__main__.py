"""``python -m gcs`` is the ``gcs`` command."""

from gcs.cli import main

raise SystemExit(main())
