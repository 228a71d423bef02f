import sys

try:
    from glovedrv.cli.main import console

    console()
except KeyboardInterrupt:  # Ctrl-C while the commands are still being imported: no traceback
    sys.exit(130)
