"""One module per `kappa` subcommand; each defines register(subparsers) and run(args)."""
