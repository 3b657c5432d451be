"""``python3 -m app.study``: the study's command line (:mod:`app.study.cli`)."""

from app.study.cli import main

raise SystemExit(main())
