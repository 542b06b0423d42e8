"""What is done with a policy's rollouts: the poses it visits, how close it comes to a goal pose, its video."""
