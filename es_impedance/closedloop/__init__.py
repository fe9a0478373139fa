"""Closed-loop MuJoCo runs of a controller on its arm, with energy ledgers, and the
passive environments they run against.

    simulate            simulate(): fixed or moving goals (optional goal and stiffness
                        schedules, the tank in the ledger), the integrator's error estimate
    loop                the one MuJoCo ledger loop simulate() runs
    tracking            simulate_tracking(): simulate() with update and schedules, as a TrackingRun
    passive             the verifier's passive test environments
    random_environments seeded random passive environments around a tool

Importing this package loads nothing heavy: import the modules you need.
"""
