"""``python -m handeyed``: the same as the ``handeyed`` command."""

from handeyed.cli import main

raise SystemExit(main())
