"""Helpers every layer uses and that know nothing of the robot: the input rules and the one
wording of a refused value (``checks``), argparse types built on them (``argtypes``) and the
bench harness (``benchmark``)."""
