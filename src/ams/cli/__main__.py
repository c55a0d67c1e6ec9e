"""`python -m ams.cli`, as the tests run the command."""

from ams.cli import main

main()
