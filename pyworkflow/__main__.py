import sys

from pyworkflow.cli import main

sys.exit(main())
