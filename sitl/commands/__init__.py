"""The `sitl` command's sub-commands, one module each (or a few that belong
together): each adds its own parsers, naming the function that runs it."""
from . import fidelity, gen_data, landings, links, run, runs, selfplay, traffic

# in the order `sitl --help` lists them
MODULES = (selfplay, traffic, gen_data, run, links, landings, fidelity, runs)
