import sys

from glovedrv.cli.main import main

sys.exit(main())
