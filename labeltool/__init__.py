"""The viser web app in which annotators label edge traversability."""
