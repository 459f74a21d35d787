"""``segarm models``: the checkpoints the package ships and names (:mod:`agents.registry`), a table or JSON."""

from __future__ import annotations

import json


def run(args) -> int:
    from .. import registry  # (imported here: ``segarm --help`` builds every parser without it)

    print(json.dumps(registry.records(), indent=1, default=str) if args.json else registry.table())
    return 0
