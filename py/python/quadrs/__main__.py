"""``python -m quadrs`` prints the version and the scenario names."""

from __future__ import annotations

import quadrs

print(f"quadrs: scenarios {', '.join(quadrs.SCENARIO_NAMES)}; figures: python -m quadrs.figures --out DIR")
