import sys

from swarmshape.cli.main import main

sys.exit(main())
