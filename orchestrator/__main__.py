"""``python -m orchestrator``: the ``fleet`` command line."""

from orchestrator.cli import main

raise SystemExit(main())
