"""The co-simulation: the Tick/Command ports, the loop, the phases of a procedure."""
