"""`python -m sim_client`: the same commands as the `sim_client` script."""

from sim_client.cli import main

main()
