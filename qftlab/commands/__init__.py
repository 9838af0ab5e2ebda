"""The subcommands of ``qftlab``, one module each (``add_parser(subparsers)`` + ``run(args)``)."""
