"""Closed-loop MuJoCo runs of a controller on its arm, with energy ledgers, and the
passive environments they run against.

    simulate            fixed-goal runs (simulate) with the integrator's error estimate
    tracking            runs with moving goals and stiffness schedules (the tank ledger)
    passive             the verifier's passive test environments
    random_environments seeded random passive environments around a tool

Importing this package loads nothing heavy: import the modules you need.
"""
