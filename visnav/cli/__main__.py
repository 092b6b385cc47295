import sys

from visnav.cli import main

__all__: list[str] = []

sys.exit(main())
