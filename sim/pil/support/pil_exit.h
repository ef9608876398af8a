/*
 * Exit statuses of the programs the harness (sim/pil/targets.py) runs: the PIL runner's, and
 * the fault exit of the Cortex-M startup (arm_startup.c) that every QEMU program links.
 * Test support.
 */
#ifndef PIL_EXIT_H
#define PIL_EXIT_H

#define PIL_EXIT_OK 0
#define PIL_EXIT_BAD_VECTOR 2
#define PIL_EXIT_BAD_EVENT 3
#define PIL_EXIT_FAULT 86

#endif /* PIL_EXIT_H */
