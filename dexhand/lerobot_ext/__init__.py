"""The LeRobot glue: type registrations, the gymnasium env and the ``dexhand`` CLI."""
