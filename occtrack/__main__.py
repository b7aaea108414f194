import sys

from occtrack.cli import main

sys.exit(main())
