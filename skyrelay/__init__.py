"""SkyRelay's umbrella package: what every process shares.

``skyrelay.clock`` is the one notion of time (scaled wall clock or the lockstep loop's
virtual clock, one validation of ``--speedup``); ``skyrelay.lockstep`` is the clock
protocol that keeps the fleet, the network emulator and the ground station on one
virtual clock; ``skyrelay.outputs`` writes every output file whole or not at all;
``skyrelay.lazy`` lets a package's names load their module on first use. None of them
imports the planner, the simulator or the ground station, so each of them may import
these.
"""
