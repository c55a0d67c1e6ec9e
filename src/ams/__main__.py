"""`python -m ams` (and `torchrun ... -m ams train ...`): the ams command."""

from ams.cli import main

main()
