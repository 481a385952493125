"""`hgjax.trial.rollout` under the public path `hgjax.rollout`: the same module, not a copy."""

import sys

from hgjax.trial import rollout

sys.modules[__name__] = rollout
