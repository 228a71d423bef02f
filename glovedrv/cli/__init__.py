"""The ``glovedrv`` command line: one module per subcommand (see main.COMMANDS)."""
