"""The core without the ``lmi`` extra: outside test_baselines.py, whose module-level skip needs cvxpy."""

import subprocess
import sys


def test_core_imports_without_cvxpy() -> None:
    """``import rrlqr`` and the baselines module work with cvxpy unimportable; the LMI designs say why not."""
    code = (
        "import sys; sys.modules['cvxpy'] = None\n"
        "import rrlqr, rrlqr.baselines as bl, rrlqr._cli_compare\n"
        "import numpy as np\n"
        "m = rrlqr.PolytopicModel(np.eye(1), np.eye(1), [np.zeros((1, 1))], [np.zeros((1, 1))])\n"
        "assert bl.lqr_nominal(m, rrlqr.Weights.identity(1, 1)).status == 'optimal'\n"
        "try:\n    bl.quadratic_stabilization(m)\nexcept bl.MissingExtraError as e:\n    print(e)\n"
        "else:\n    sys.exit('no MissingExtraError without cvxpy')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "'lmi' extra" in out.stdout
