"""What an input may ask of lcons, in one place: file size, nesting, alias expansion, agents, R^n's
dimension, sweep members. Past a bound the input is refused with one line (docs/decisions.md,
Hostile input), so that a few hostile bytes or a typo cannot take minutes or gigabytes."""

#: bytes of a scenario or sweep file (a scenario of 10^4 agents' initial states is ~1 MB)
MAX_FILE_BYTES = 16 * 2**20
#: mappings and sequences inside one another (scenarios use 5)
MAX_DEPTH = 64
#: scalars and collections once every YAML alias is expanded (10^4 agents' states are ~10^5)
MAX_NODES = 10**6
#: agents and R^n dimensions beyond which the arrays alone would not fit a workstation's memory
#: (one (n, 3, 3) state of 10^7 agents is 720 MB; R^n elements are (n + 1)^2 numbers each)
MAX_AGENTS, MAX_DIMENSION = 10_000_000, 1000
#: sweep members unless the user asks for more (--max-members): a typo in a grid (10^10 members)
#: is refused at once with its count, not found out by running out of memory
MAX_MEMBERS = 10**7
