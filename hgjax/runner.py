"""`hgjax.host.runner` under the public path `hgjax.runner`: the same module, not a copy."""

import sys

from hgjax.host import runner

sys.modules[__name__] = runner
