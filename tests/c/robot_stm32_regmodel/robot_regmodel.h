/*
 * What robot_board_stm32f1.c sees of the register model when built with -DROBOT_REG_MODEL
 * (host tests): every ROBOT_REG(address) becomes a call into the model, and the interrupt masking
 * (PRIMASK) is the model's.
 *
 * ROBOT_REG(a) must stay an lvalue (the board writes `REG = v`, `REG |= v`), so each access gets a
 * fresh cell holding the register's value.  At the next access (or call into the model) the cell is
 * looked at: changed, the access was a write (or a read-modify-write) and the register's write hook
 * runs with the new value; unchanged, it was a read and the read's side effects run (SR1 then SR2
 * clearing ADDR, a DR read clearing RXNE or EOC...).  So effects keep the program order, one access
 * late.  A write of the very value the cell showed counts as a read: the model shows write-triggered
 * registers (BSRR, BRR, IWDG_KR, the I2C DR) with values the board never writes, and the board never
 * read-modify-writes a register whose read has side effects.
 */
#ifndef ROBOT_REGMODEL_H
#define ROBOT_REGMODEL_H

#include <stdint.h>

volatile uint32_t *regmodel_access(uint32_t addr);
uint32_t robot_irq_save(void);
void robot_irq_restore(uint32_t primask);

#define ROBOT_REG(addr) (*regmodel_access(addr))

#endif /* ROBOT_REGMODEL_H */
