/* The fuzz target (harness.c) and what the custom mutator (mutator.c) needs
 * of it: the lengths of the header and of one record (records.h), read by
 * the same code that runs them. */
#ifndef FUZZ_HARNESS_H
#define FUZZ_HARNESS_H
#include <stddef.h>
#include <stdint.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
size_t fuzz_header_len(const uint8_t *p, size_t n);
size_t fuzz_record_len(const uint8_t *p, size_t n);
#endif
