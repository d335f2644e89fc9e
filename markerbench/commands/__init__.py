"""markerbench.commands"""
