"""``python -m fslab.cli``: the ``fslab`` console script."""

from fslab.cli.app import main

raise SystemExit(main())
