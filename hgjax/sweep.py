"""`hgjax.host.sweep` under the public path `hgjax.sweep`: the same module, not a copy."""

import sys

from hgjax.host import sweep

sys.modules[__name__] = sweep
