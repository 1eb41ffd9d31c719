"""Process shells: each moves messages between Zenoh and a pure core (sim engine, planner, controller)."""
