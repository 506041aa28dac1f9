"""``python -m flutterwatch``: the same as the ``flutterwatch`` command."""

from flutterwatch.cli import main

raise SystemExit(main())
