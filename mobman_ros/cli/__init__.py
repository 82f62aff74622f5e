"""Command-line tools: thin translators from arguments and files to the core."""
