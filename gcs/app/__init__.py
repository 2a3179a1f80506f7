"""The ground-station application: the live loop that ``cuas gcs`` and ``cuas run`` drive."""
