"""``python -m fslab.benchmarks.scaling``: the cost-growth benchmark."""

from fslab.benchmarks.scaling.runner import main

raise SystemExit(main())
