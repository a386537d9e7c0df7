"""Suite-wide settings.

The longest test files run first.  ``--dist loadfile`` (pyproject.toml) hands whole
files to the two workers in collection order, so a long file collected last (the
alphabet put ``test_vehicle_plant.py`` there) leaves one worker running it alone at the
end; longest first, the workers finish together.  The order is the only change: every
test file still runs whole, in one process.
"""

#: the files of the largest total time (``python -m pytest --durations=80``, summed per
#: file), longest first; the others follow in their usual order.
LONGEST_FIRST = (
    "test_simulate_stepper.py", "test_formation_members.py",
    "test_compiled.py", "test_vehicle_plant.py", "test_benchmark.py",
    "test_environment_keys.py", "test_tracking.py", "test_error_dynamics.py",
    "test_examples.py", "test_formation.py", "test_outputs.py", "test_api.py",
    "test_complementary_filter.py", "test_montecarlo_reliability.py", "test_plots.py",
    "test_path_following.py",
)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # stable sort
