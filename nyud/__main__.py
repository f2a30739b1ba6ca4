import sys

from nyud.cli import main

sys.exit(main())
