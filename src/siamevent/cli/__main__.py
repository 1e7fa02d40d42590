import sys

from siamevent.cli import main

sys.exit(main())
