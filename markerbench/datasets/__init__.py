"""markerbench.datasets"""
