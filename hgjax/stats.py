"""`hgjax.analysis.stats` under the public path `hgjax.stats`: the same module, not a copy."""

import sys

from hgjax.analysis import stats

sys.modules[__name__] = stats
