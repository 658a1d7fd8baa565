import sys

from fmicpem.cli import main

sys.exit(main())
