"""A third simulated cell, built from :mod:`vaplan.sim`'s public names only: a finger presses a
button (two subtasks: P1 reach above the button, P2 press it). A world, its modules, a judge."""
