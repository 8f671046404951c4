"""The experiment layer: everything above the plant and the control laws.

Configuration (``config``), the controller registry (``registry``: names and entry points,
resolved on first use, as Gymnasium's ``make`` finds environments), single runs (``run``),
comparisons and evaluations (``evaluate``, ``faults_eval``), training runs (``training``),
sweeps and where they run (``sweep``, ``executors``), reports (``report``), results folders
and manifests (``results``), command-line plumbing (``cli``) and the commands behind
``scripts/`` (``commands``).

Data flow one way: ``arm_models`` -> ``armsim`` (plant) -> ``controllers`` (laws) -> this
layer -> ``scripts``. Nothing in the plant modules imports this package, and this package
reaches controllers only through the registry (``tests/test_layering.py``).
"""

from armsim import plots  # noqa: E402
from controllers import registry  # noqa: E402

plots.set_names(registry.shipped())  # one look per shipped controller in every figure
