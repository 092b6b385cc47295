import sys

from visnav.cli import main

sys.exit(main())
