"""`python -m demdeck.lint lint DECK` / `python -m demdeck.lint import DECK --out scene.toml`."""

from .cli import main

raise SystemExit(main())
