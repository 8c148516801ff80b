"""The rollout layer: where a policy meets a simulator.

Above both stages (neither imports the other's implementations): LIBERO's episode loop
(:mod:`.episode`), evaluation (:mod:`.evaluate`), demo collection with DART noise and DAgger
(:mod:`.collect`), the one policy registry that also knows the simulator's scripted expert
(:mod:`.policies`), and the commands built on them (:mod:`.cli`).
"""
