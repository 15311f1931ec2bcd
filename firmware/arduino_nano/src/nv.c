/* nv.c - block reads and verified block writes over the nv.h seam (settings, key, marks). */
#include "nv.h"

void nv_read_block(uint16_t addr, uint8_t *b, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++)
        b[i] = nv_read((uint16_t)(addr + i));
}

uint8_t nv_write_block(uint16_t addr, const uint8_t *b, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++)
        nv_update((uint16_t)(addr + i), b[i]);
    for (uint8_t i = 0; i < n; i++)
        if (nv_read((uint16_t)(addr + i)) != b[i])
            return 0;
    return 1;
}
