import sys

from dhcvt.cli import main

sys.exit(main())
