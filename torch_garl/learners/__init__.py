"""The learning loops, built from the env, the SOM, the policies, TTD and the GA."""
