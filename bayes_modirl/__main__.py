"""``python -m bayes_modirl`` runs the command line."""

import sys

from bayes_modirl.workflow.cli import main

sys.exit(main())
