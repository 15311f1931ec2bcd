/*
 * nv.h - the EEPROM seam of settings.c.
 *
 * On the Nano: the Arduino EEPROM library (nv_eeprom.cpp). In host tests:
 * a fake array that tests can corrupt.
 */
#ifndef NV_H
#define NV_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

uint8_t nv_read(uint16_t addr);
/* Writes only when the byte differs (EEPROM wear); blocks ~3.4 ms a byte. */
void nv_update(uint16_t addr, uint8_t value);

/* n bytes from addr (nv.c, over the two above). */
void nv_read_block(uint16_t addr, uint8_t *b, uint8_t n);
/* Write n bytes (only those that differ) and read them back: 1 when all read back right. */
uint8_t nv_write_block(uint16_t addr, const uint8_t *b, uint8_t n);

#ifdef __cplusplus
}
#endif

#endif /* NV_H */
