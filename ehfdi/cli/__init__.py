"""The ``ehfdi`` command line: one module per subcommand."""
