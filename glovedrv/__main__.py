import sys

try:
    from glovedrv.cli.main import main

    sys.exit(main())
except KeyboardInterrupt:  # Ctrl-C while the commands are still being imported: no traceback
    sys.exit(130)
