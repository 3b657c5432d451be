"""One router per resource; each route converts, calls the engine off the loop, converts back."""
