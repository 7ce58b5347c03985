"""One scripted demonstrator per task, each in the module named after its task (mgtorch/envs/tasks/<task>.py)."""
