"""`python -m rollcan` runs the command line."""

from rollcan.cli import main

raise SystemExit(main())
