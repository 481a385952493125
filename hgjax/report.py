"""`hgjax.analysis.report` under the public path `hgjax.report`: the same module, not a copy."""

import sys

from hgjax.analysis import report

sys.modules[__name__] = report
