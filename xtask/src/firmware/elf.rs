//! A dependency-free reader of the ELF32 little-endian section headers and symbol table.
/// `SHT_PROGBITS`.
pub const SHT_PROGBITS: u32 = 1;
/// `SHT_SYMTAB`.
pub const SHT_SYMTAB: u32 = 2;
const SHF_WRITE: u32 = 1;
const SHF_ALLOC: u32 = 2;
const SHF_EXECINSTR: u32 = 4;

/// One section header.
#[derive(Debug, Clone)]
pub struct Section {
    /// Name from `.shstrtab`.
    pub name: String,
    /// `sh_type`.
    pub kind: u32,
    /// `sh_flags`.
    pub flags: u32,
    /// `sh_addr`.
    pub addr: u32,
    /// `sh_offset`.
    pub offset: u32,
    /// `sh_size`.
    pub size: u32,
}

impl Section {
    /// Occupies memory at run time.
    pub fn alloc(&self) -> bool {
        self.flags & SHF_ALLOC != 0
    }
    /// Writable at run time.
    pub fn writable(&self) -> bool {
        self.flags & SHF_WRITE != 0
    }
    /// Holds code.
    pub fn exec(&self) -> bool {
        self.flags & SHF_EXECINSTR != 0
    }
}

/// One symbol-table entry.
#[derive(Debug, Clone)]
pub struct Symbol {
    /// Name from the linked string table.
    pub name: String,
    /// `st_value` (the address; bit 0 set for Thumb functions).
    pub value: u32,
    /// `st_size`.
    pub size: u32,
    /// `st_shndx`.
    pub shndx: u16,
}

/// The parts of an ELF file the size report and the float check need.
pub struct Elf<'a> {
    /// The file.
    pub bytes: &'a [u8],
    /// Section headers, index 0 included.
    pub sections: Vec<Section>,
    /// Every `.symtab` entry.
    pub symbols: Vec<Symbol>,
}

fn u16_at(b: &[u8], at: usize) -> Result<u16, String> {
    b.get(at..at + 2)
        .map(|s| u16::from_le_bytes([s[0], s[1]]))
        .ok_or_else(|| format!("truncated ELF (offset {at})"))
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, String> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        .ok_or_else(|| format!("truncated ELF (offset {at})"))
}

fn c_str(b: &[u8], at: usize) -> String {
    let tail = b.get(at..).unwrap_or(&[]);
    let end = tail.iter().position(|&c| c == 0).unwrap_or(tail.len());
    String::from_utf8_lossy(&tail[..end]).into_owned()
}

impl<'a> Elf<'a> {
    /// Parses a 32-bit little-endian ELF file.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, String> {
        if bytes.get(..4) != Some(b"\x7fELF".as_slice()) {
            return Err("not an ELF file".into());
        }
        if bytes.get(4) != Some(&1) || bytes.get(5) != Some(&1) {
            return Err("not a 32-bit little-endian ELF file".into());
        }
        let shoff = u32_at(bytes, 0x20)? as usize;
        let shentsize = usize::from(u16_at(bytes, 0x2e)?);
        let shnum = usize::from(u16_at(bytes, 0x30)?);
        let shstrndx = usize::from(u16_at(bytes, 0x32)?);
        if shentsize < 40 {
            return Err(format!("section header entries of {shentsize} bytes"));
        }
        let mut raw = Vec::with_capacity(shnum);
        for i in 0..shnum {
            let h = shoff + i * shentsize;
            raw.push((
                u32_at(bytes, h)?,
                Section {
                    name: String::new(),
                    kind: u32_at(bytes, h + 4)?,
                    flags: u32_at(bytes, h + 8)?,
                    addr: u32_at(bytes, h + 12)?,
                    offset: u32_at(bytes, h + 16)?,
                    size: u32_at(bytes, h + 20)?,
                },
                u32_at(bytes, h + 24)?,
            ));
        }
        let names_at = raw
            .get(shstrndx)
            .map(|(_, s, _)| s.offset as usize)
            .ok_or("no section name table")?;
        let mut sections = Vec::with_capacity(shnum);
        let mut links = Vec::with_capacity(shnum);
        for (name, mut sec, link) in raw {
            sec.name = c_str(bytes, names_at + name as usize);
            sections.push(sec);
            links.push(link as usize);
        }
        let mut symbols = Vec::new();
        for (i, sec) in sections.iter().enumerate() {
            if sec.kind != SHT_SYMTAB {
                continue;
            }
            let strtab = sections
                .get(links[i])
                .map(|s| s.offset as usize)
                .ok_or("symbol table without string table")?;
            let start = sec.offset as usize;
            for e in (0..sec.size as usize / 16).map(|k| start + 16 * k) {
                symbols.push(Symbol {
                    name: c_str(bytes, strtab + u32_at(bytes, e)? as usize),
                    value: u32_at(bytes, e + 4)?,
                    size: u32_at(bytes, e + 8)?,
                    shndx: u16_at(bytes, e + 14)?,
                });
            }
        }
        Ok(Self {
            bytes,
            sections,
            symbols,
        })
    }

    /// `[start, end)` address ranges of Thumb code: from each `$t` mapping symbol to the
    /// next mapping symbol (or the end of its executable section).
    pub fn code_ranges(&self) -> Vec<(u32, u32)> {
        let mut ranges = Vec::new();
        for (idx, sec) in self.sections.iter().enumerate() {
            if !(sec.exec() && sec.kind == SHT_PROGBITS) {
                continue;
            }
            let mut marks: Vec<(u32, bool)> = self
                .symbols
                .iter()
                .filter(|s| usize::from(s.shndx) == idx)
                .filter_map(|s| {
                    let code = s.name == "$t" || s.name.starts_with("$t.");
                    let data = s.name == "$d" || s.name.starts_with("$d.");
                    (code || data).then_some((s.value, code))
                })
                .collect();
            marks.sort();
            let end = sec.addr + sec.size;
            for (k, &(at, code)) in marks.iter().enumerate() {
                let next = marks.get(k + 1).map_or(end, |m| m.0).min(end);
                if code && next > at {
                    ranges.push((at, next));
                }
            }
        }
        ranges
    }

    /// Bytes of Thumb code found by [`Elf::code_ranges`].
    pub fn code_bytes(&self) -> u32 {
        self.code_ranges().iter().map(|(a, b)| b - a).sum()
    }

    fn read_code(&self, addr: u32) -> Option<u16> {
        let sec = self
            .sections
            .iter()
            .find(|s| s.exec() && s.addr <= addr && addr + 2 <= s.addr + s.size)?;
        let at = (sec.offset + addr - sec.addr) as usize;
        self.bytes
            .get(at..at + 2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
    }

    /// 32-bit Thumb instructions in the coprocessor space (`0b111x_11xx` first halfword):
    /// on ARMv7-M these are exactly the FP (VFP, coprocessors 10/11) and other coprocessor
    /// instructions.
    pub fn coprocessor_instructions(&self) -> usize {
        let mut count = 0;
        for (start, end) in self.code_ranges() {
            let mut pc = start;
            while pc + 2 <= end {
                let Some(hw) = self.read_code(pc) else { break };
                if matches!(hw >> 11, 0b11101..=0b11111) {
                    if hw & 0xec00 == 0xec00 {
                        count += 1;
                    }
                    pc += 4;
                } else {
                    pc += 2;
                }
            }
        }
        count
    }
}
