"""`hgjax.trial.params` under the public path `hgjax.params`: the same module, not a copy."""

import sys

from hgjax.trial import params

sys.modules[__name__] = params
