"""Built-in continual-learning strategies, registered under nicag.strategies like any third party's."""
