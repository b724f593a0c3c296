"""Example plants for ``plant.type: python`` scenarios (SPEC §5) and the ground-truth tests."""
